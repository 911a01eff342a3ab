"""The training images of the ORB-SLAM3 peer's vocabulary: real photographs and rendered frames.

ORB-SLAM3 (the external peer, ``peers/orbslam3/``) needs a DBoW2 vocabulary; its builder
(``peers/orbslam3/vocabulary.py``, run by ``rovlib.methods.orbslam3.peer_vocabulary``) takes image
files. This module says which: the real underwater
photographs in ``data/`` (the 12 EUVP raw images and their 12 reference enhancements, the 12 SUBVO
pool-floor frames) and left images rendered by the simulator along the ``combined`` scenario
(heading, surge and distance 0.2–0.6 m all changing), one every ``every_s`` seconds, for seeds
``SEEDS``. The evaluations use seeds 0–12 (tests, notebooks, the five paired seeds of the
campaigns), so 100–102 are worlds none of them flies: their seabed mosaics arrange the same 12
EUVP photographs differently, which is as close to "unseen floor" as a simulator built from those
photographs gets.

Rendered frames are cached in ``folder/rendered-<key>/`` with ``key`` a hash of the simulator's
source and the parameters, so they are rendered once per simulator version (an older version's
folder is removed when a new one is rendered).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import cv2

from rovlib.core import config, data
from rovlib.core.errors import RovlibError
from rovlib.sim.recording import build_camera, fly
from rovlib.control.missions import scenario

SEEDS = (100, 101, 102)
SCENARIO = "combined"


def real_images() -> list[Path]:
    """The real photographs, in a fixed order."""
    root = data.data_path()
    files = []
    for pattern in ("underwater_euvp/raw/*.jpg", "underwater_euvp/reference/*.jpg",
                    "subvo_pool/images/*.jpg"):
        found = sorted(root.glob(pattern))
        if not found:
            raise RovlibError(f"no training images {root / pattern}")
        files += found
    return files


def _key(seeds, duration_s, every_s) -> str:
    digest = hashlib.sha256(repr((tuple(seeds), duration_s, every_s, SCENARIO)).encode())
    for source in sorted((Path(__file__).parent).glob("*.py")):
        digest.update(source.read_bytes())
    return digest.hexdigest()[:12]


def rendered_images(folder: str | os.PathLike, seeds=SEEDS, duration_s: float = 90.0,
                    every_s: float = 2.0) -> list[Path]:
    """Left images rendered along the scenario for each seed (cached, see the module docstring)."""
    folder = Path(folder)
    target = folder / f"rendered-{_key(seeds, duration_s, every_s)}"
    if not target.is_dir():
        folder.mkdir(parents=True, exist_ok=True)
        partial = Path(tempfile.mkdtemp(prefix=".rendered.", dir=folder))
        partial.chmod(0o755)
        try:
            step = max(1, round(every_s * config.FRAME_RATE_HZ))  # flown at the loop's rate
            for seed in seeds:
                camera = build_camera(seed=seed)
                for k, frame in enumerate(fly(scenario(SCENARIO), duration_s, seed=seed,
                                              render=False, camera=camera)):
                    if k % step == 0:
                        left, _, _ = camera.render(frame.eta)
                        cv2.imwrite(str(partial / f"seed{seed}_{k // step:03d}.png"), left)
            try:
                os.replace(partial, target)
            except OSError:
                if not target.is_dir():
                    raise
                # another process (a study beside this one) rendered the same frames first
                shutil.rmtree(partial, ignore_errors=True)
            for stale in folder.glob("rendered-*"):  # frames of an older simulator
                if stale != target:
                    shutil.rmtree(stale, ignore_errors=True)
        except BaseException:
            shutil.rmtree(partial, ignore_errors=True)
            raise
    return sorted(target.glob("*.png"))


def training_images(folder: str | os.PathLike) -> list[Path]:
    """Real photographs, then rendered frames: the vocabulary's training set."""
    return real_images() + rendered_images(folder)

