"""Draw the orientation pattern in every projection (the README's picture).

python examples/convention_picture.py docs/images/conventions.png
"""

import sys
from pathlib import Path

import lightprobe
from lightprobe.demo import contact_sheet
from lightprobe.io.layouts import faces_to_layout

out = Path(sys.argv[1] if len(sys.argv) > 1 else "conventions.png")
pat = lightprobe.pattern(128)
row = []
for name, size in [
    ("latlong", 512),
    ("cube (hcross)", 128),
    ("sphere", 256),
    ("angular", 256),
    ("octahedral", 256),
    ("paraboloid", 128),
]:
    env = pat.to(name.split()[0], size)
    pixels = faces_to_layout(env.faces, "hcross") if env.projection.name == "cube" else env.pixels
    row.append((name, pixels, 0.0))
contact_sheet([("pattern", row)], out, height=200)
print(f"wrote {out}")
