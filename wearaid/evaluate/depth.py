"""``wearaid eval depth``: our stereo stage against rendered truth, and against real pairs.

Measures, over the pixels that have ground truth: ``valid_fraction`` (we produced a disparity),
``bad_pixel_rate`` (of those, |error| > 1 px) and the median absolute depth error in bands of
true depth. The real pairs of ../shared/data (KITTI 2012 000070, Middlebury 2014 motorcycle)
are scored the same way when that folder is present, scaled down so that their disparities
fit our matcher's range, to compare the simulator's difficulty with real streets.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from wearaid.config import Config
from wearaid.depth.calibration import StereoCalibration
from wearaid.depth.stereo import DepthStage
from wearaid.evaluate.frames import (
    MIDDLEBURY_MOTORCYCLE_CALIB,
    read_image,
    read_middlebury_motorcycle,
)

BANDS_M = {"0-1": (0.0, 1.0), "1-2": (1.0, 2.0), "2-3": (2.0, 3.0), "3-5": (3.0, 5.0)}

#: Where the real recordings live (beside the repository).
SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"


def score_disparity(
    disp: NDArray[np.float32], disp_true: NDArray[np.float64], fb_px_m: float,
    doffs_px: float = 0.0,
) -> dict[str, Any]:
    """The depth measures of one frame; ``disp_true`` NaN where there is no truth."""
    has_truth = np.isfinite(disp_true) & (disp_true + doffs_px > 0)
    est_ok = has_truth & np.isfinite(disp)
    n_truth = int(has_truth.sum())
    err_px = np.abs(disp[est_ok] - disp_true[est_ok])
    z_true = fb_px_m / (disp_true[est_ok] + doffs_px)
    z_est = fb_px_m / np.maximum(disp[est_ok] + doffs_px, 1e-6)
    bands: dict[str, float] = {}
    for name, (lo, hi) in BANDS_M.items():
        sel = (z_true >= lo) & (z_true < hi)
        bands[name] = float(np.median(np.abs(z_est[sel] - z_true[sel]))) if sel.sum() >= 20 \
            else float("nan")
    return {
        "valid_fraction": float(est_ok.sum() / n_truth) if n_truth else float("nan"),
        "bad_pixel_rate": float(np.mean(err_px > 1.0)) if len(err_px) else float("nan"),
        "median_abs_error_m": bands,
        "_samples": (z_true, z_est, err_px, n_truth),
    }


def _pool(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """Pool the per-pixel samples of several frames into one set of measures."""
    z_true = np.concatenate([e["_samples"][0] for e in entries])
    z_est = np.concatenate([e["_samples"][1] for e in entries])
    err = np.concatenate([e["_samples"][2] for e in entries])
    n_truth = sum(e["_samples"][3] for e in entries)
    bands: dict[str, float] = {}
    for name, (lo, hi) in BANDS_M.items():
        sel = (z_true >= lo) & (z_true < hi)
        bands[name] = float(np.median(np.abs(z_est[sel] - z_true[sel]))) if sel.sum() >= 20 \
            else float("nan")
    return {
        "valid_fraction": float(len(err) / n_truth) if n_truth else float("nan"),
        "bad_pixel_rate": float(np.mean(err > 1.0)) if len(err) else float("nan"),
        "median_abs_error_m": bands,
    }


def _nan_median(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.median(finite)) if finite else float("nan")


def _public(entry: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in entry.items() if not k.startswith("_")}


def match_real_pair(
    left: NDArray[np.uint8], right: NDArray[np.uint8], disp_true: NDArray[np.float64],
    f_px: float, baseline_m: float, scale: float, config: Config,
) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """Our matcher's disparity of a real rectified pair resized by ``scale``, and the truth
    at that size (both in pixels of the resized pair)."""
    size = (round(left.shape[1] * scale), round(left.shape[0] * scale))
    small_l = np.asarray(cv2.resize(left, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
    small_r = np.asarray(cv2.resize(right, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
    truth = np.asarray(cv2.resize(disp_true.astype(np.float32), size,
                                  interpolation=cv2.INTER_NEAREST))
    f = f_px * scale
    K = np.array([[f, 0, size[0] / 2], [0, f, size[1] / 2], [0, 0, 1.0]])
    calib = StereoCalibration(size, K, np.zeros(5), K.copy(), np.zeros(5), np.eye(3),
                              np.array([-baseline_m, 0.0, 0.0]), rectified=True)
    # A fixed range at these scales (the scenes' nearest points fit in 64 px), as when these
    # figures were first measured: the automatic one would search for points 0.47 m away. The
    # pair is scaled here already, and matched at that size.
    depth_cfg = replace(config.depth, max_range_m=100.0,
                        num_disparities=config.depth.num_disparities or 64, process_width_px=0)
    stage = DepthStage(calib, depth_cfg)
    return stage.disparity(small_l, small_r), truth.astype(np.float64) * scale


def _real_pair(
    name: str, left: NDArray[np.uint8], right: NDArray[np.uint8], disp_true: NDArray[np.float64],
    f_px: float, baseline_m: float, doffs_px: float, scale: float, config: Config,
) -> dict[str, Any]:
    """Score our matcher on a real rectified pair resized by ``scale``."""
    disp, truth = match_real_pair(left, right, disp_true, f_px, baseline_m, scale, config)
    entry = score_disparity(disp, truth, f_px * scale * baseline_m, doffs_px * scale)
    entry["name"] = f"{name} (x{scale:g})"
    return entry


KITTI_F_PX, KITTI_BASELINE_M = 718.856, 0.53716


def kitti_pair(folder: Path = SHARED_DATA) -> tuple[NDArray[np.uint8], NDArray[np.uint8],
                                                    NDArray[np.float64]] | None:
    """KITTI 000070's left and right images and its LiDAR disparity (NaN where none), or
    None when ../shared/data does not have it."""
    kitti = folder / "kitti2012_000070"
    if not (kitti / "image_0").is_dir():
        return None
    left = read_image(next((kitti / "image_0").glob("*.png")), cv2.IMREAD_GRAYSCALE)
    right = read_image(next((kitti / "image_1").glob("*.png")), cv2.IMREAD_GRAYSCALE)
    raw = read_image(next((kitti / "disp_noc").glob("*.png")), cv2.IMREAD_UNCHANGED)
    disp = raw.astype(np.float64) / 256.0
    disp[raw == 0] = np.nan
    return left, right, disp


def real_pairs(config: Config, folder: Path = SHARED_DATA) -> list[dict[str, Any]]:
    """KITTI 000070 and Middlebury motorcycle, when ../shared/data has them."""
    out: list[dict[str, Any]] = []
    kitti = kitti_pair(folder)
    if kitti is not None:
        out.append(_real_pair("kitti2012_000070", *kitti, KITTI_F_PX, KITTI_BASELINE_M, 0.0,
                              0.25, config))
    moto = folder / "middlebury2014_motorcycle"
    if (moto / "motorcycle_left.png").is_file():
        out.append(_real_pair("middlebury2014_motorcycle", *read_middlebury_motorcycle(moto),
                              *MIDDLEBURY_MOTORCYCLE_CALIB, 0.5, config))
    return out


def evaluate_depth(
    config: Config, names: Sequence[str] | None = None, *, seed: int = 0,
    real_data: bool = True, progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """The JSON of ``wearaid eval depth``."""
    from wearaid.sim.render import renderer_for, rig_calibration
    from wearaid.sim.scenario import builtin_scenario_names, load_scenario

    calib = rig_calibration(config.sim)
    stage = DepthStage(calib, config.depth)
    fb = float(stage.K[0, 0] * stage.baseline_m)
    scenarios: list[dict[str, Any]] = []
    for name in names or builtin_scenario_names():
        scenario = load_scenario(name)
        renderer = renderer_for(scenario, config.sim)
        frames = []
        for frac in (0.1, 0.5, 0.9):
            rendered = renderer.render(scenario.walk.duration_s * frac, seed)
            disp = stage.match(*stage.rectify(rendered.left, rendered.right))
            with np.errstate(divide="ignore", invalid="ignore"):
                truth = fb / stage.sample(rendered.depth).astype(np.float64)
            truth[~np.isfinite(truth)] = np.nan
            frames.append(score_disparity(disp, truth, fb))
        pooled = _pool(frames)
        pooled["name"] = scenario.name
        scenarios.append(pooled)
        if progress is not None:
            progress(f"{scenario.name}: bad {pooled['bad_pixel_rate']:.3f}, 1-2 m error "
                     f"{pooled['median_abs_error_m']['1-2']:.3f} m")
    overall = {
        "valid_fraction": float(np.mean([s["valid_fraction"] for s in scenarios])),
        "bad_pixel_rate": float(np.mean([s["bad_pixel_rate"] for s in scenarios])),
        "median_abs_error_m": {b: _nan_median([s["median_abs_error_m"][b] for s in scenarios])
                               for b in BANDS_M},
    }
    report: dict[str, Any] = {"scenarios": scenarios, "overall": overall}
    if real_data:
        report["real"] = [_public(e) for e in real_pairs(config)]
    return report
