"""The paper's constants and rovlib's defaults, in one place.

Numbers quoted from Hożyń & Żak (2021) carry the section they come from. Where the paper is silent or
misprinted (docs/design.md, § Errata), the value is rovlib's reconstruction and says so.
"""

from __future__ import annotations

# §2.3.5: image resolution of both cameras.
IMAGE_WIDTH_PX = 768
IMAGE_HEIGHT_PX = 576

# §2.3.5 prints f = 47.5 mm but no sensor size. Only the focal length in pixels, f / pixel size,
# enters the overlap curves (Figs 5–8) and eq. (7); the paper's stated conclusions pin it near
# 864 px (notebook 03_rig_geometry; docs/design.md, § Camera). We realise that as f = 4.75 mm
# (the printed value with the decimal point moved) on 5.5 µm square pixels: a 4.22 x 3.17 mm
# sensor, about 1/3.6".
FOCAL_LENGTH_M = 4.75e-3
PIXEL_SIZE_M = 5.5e-6
PRINTED_FOCAL_LENGTH_M = 47.5e-3

# §2.3.5: both overlaps ("corresponding region of visibility") must be at least 75 %.
REQUIRED_OVERLAP = 0.75

# §2.3.5, Fig. 8 and §2.4: rig and motion parameters of the overlap study.
FIG8_BASELINE_M = 0.300
FIG8_SPEED_M_S = 0.5
FRAME_RATE_HZ = 5.0

# §2.4: one loop of the method takes less than 200 ms: the loop runs once a frame.
LOOP_PERIOD_S = 1.0 / FRAME_RATE_HZ  # 0.2 s (the same float as the literal 0.2)

# rovlib's simulated rig; the paper does not give its pool rig's baseline (docs/design.md, § Camera).
STEREO_BASELINE_M = 0.10
