"""Convert a lat-long HDR to a cube map in three lines, then check the energy.

python examples/latlong_to_cube.py IN.hdr OUT.exr
"""

import sys

import lightprobe

env = lightprobe.load(sys.argv[1]) if len(sys.argv) > 1 else lightprobe.sky(2048)
cube = env.to("cube", size=env.size // 4)
lightprobe.save(cube, sys.argv[2] if len(sys.argv) > 2 else "cube.exr", layout="hcross")
print("∫L dω in :", env.integral())
print("∫L dω out:", cube.integral())
