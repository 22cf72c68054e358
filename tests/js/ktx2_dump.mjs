// Parse a KTX2 file with ktx-parse (an independent reader) and print what it
// found as JSON, for tests/test_containers.py to check against lightprobe.
import { readFileSync } from "node:fs";
import { createHash } from "node:crypto";
import { read, KHR_SUPERCOMPRESSION_ZSTD } from "ktx-parse";
import { decompress } from "fzstd";

const sha = (bytes) => createHash("sha256").update(bytes).digest("hex");
const container = read(new Uint8Array(readFileSync(process.argv[2])));
const keyValue = {};
for (const [key, value] of Object.entries(container.keyValue)) {
  keyValue[key] = typeof value === "string" ? value : Buffer.from(value).toString("latin1");
}
const levels = container.levels.map((level) => {
  const raw =
    container.supercompressionScheme === KHR_SUPERCOMPRESSION_ZSTD
      ? decompress(level.levelData)
      : level.levelData;
  return {
    byteLength: level.levelData.byteLength,
    uncompressedByteLength: level.uncompressedByteLength,
    sha256: sha(raw),
    inflatedLength: raw.byteLength,
  };
});
const { levels: _, keyValue: __, globalData: ___, ...header } = container;
console.log(JSON.stringify({ ...header, levels, keyValue }));
