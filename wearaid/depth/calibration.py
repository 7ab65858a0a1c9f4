"""Stereo calibration: the two cameras' intrinsics and distortion and their relative pose.

Stored as plain YAML (lists of numbers), which pyyaml reads, rather than OpenCV's FileStorage
dialect, which it cannot. Validated on load: shapes, finiteness, a positive focal length and a
baseline between 1 cm and 1 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from wearaid.errors import DataError

_MIN_BASELINE_M, _MAX_BASELINE_M = 0.01, 1.0


@dataclass(frozen=True)
class StereoCalibration:
    """A calibrated stereo pair.

    Attributes
    ----------
    image_size : (width, height) in pixels
    K1, K2 : (3, 3) float64 intrinsics of the left and right cameras
    D1, D2 : (N,) float64 OpenCV distortion coefficients (k1, k2, p1, p2[, k3 ...])
    R : (3, 3) float64 rotation from the left camera's frame to the right's
    T : (3,) float64 translation of the same transform, metres (about [-baseline, 0, 0])
    rectified : True when frames arrive already rectified (the simulator, a rectifying camera)
    rms_px : the calibration's RMS reprojection error, when known
    """

    image_size: tuple[int, int]
    K1: NDArray[np.float64]
    D1: NDArray[np.float64]
    K2: NDArray[np.float64]
    D2: NDArray[np.float64]
    R: NDArray[np.float64]
    T: NDArray[np.float64]
    rectified: bool = False
    rms_px: float | None = None

    @property
    def baseline_m(self) -> float:
        """Distance between the optical centres."""
        return float(np.linalg.norm(self.T))

    @classmethod
    def ideal(
        cls, width_px: int, height_px: int, hfov_deg: float, baseline_m: float
    ) -> StereoCalibration:
        """A perfect, already rectified pinhole pair (the simulator's rig)."""
        f = (width_px / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        K = np.array(
            [[f, 0.0, (width_px - 1) / 2.0], [0.0, f, (height_px - 1) / 2.0], [0.0, 0.0, 1.0]]
        )
        zeros = np.zeros(5)
        return cls(
            image_size=(width_px, height_px),
            K1=K,
            D1=zeros,
            K2=K.copy(),
            D2=zeros.copy(),
            R=np.eye(3),
            T=np.array([-baseline_m, 0.0, 0.0]),
            rectified=True,
        )

    def to_mapping(self) -> dict[str, Any]:
        """Plain lists and numbers, as written to YAML."""
        return {
            "image_size": [int(self.image_size[0]), int(self.image_size[1])],
            "K1": self.K1.tolist(),
            "D1": self.D1.tolist(),
            "K2": self.K2.tolist(),
            "D2": self.D2.tolist(),
            "R": self.R.tolist(),
            "T": self.T.tolist(),
            "rectified": bool(self.rectified),
            "rms_px": None if self.rms_px is None else float(self.rms_px),
        }

    def save(self, path: Path) -> None:
        """Write the calibration as plain YAML."""
        path.write_text(yaml.safe_dump(self.to_mapping(), sort_keys=False), encoding="utf-8")

    @classmethod
    def from_mapping(cls, data: Any, source: str = "calibration") -> StereoCalibration:
        """Validate and build a calibration from a parsed mapping.

        Raises
        ------
        DataError
            Naming the key and the bad value.
        """
        if not isinstance(data, dict):
            raise DataError(f"{source}: expected a mapping, got {data!r}")
        known = {"image_size", "K1", "D1", "K2", "D2", "R", "T", "rectified", "rms_px"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise DataError(f"{source}.{unknown[0]}: unknown key; valid keys: {sorted(known)}")

        def array(key: str, shape: tuple[int, ...] | None, lengths: tuple[int, ...] = ()) -> Any:
            if key not in data:
                raise DataError(f"{source}.{key}: required key is missing")
            try:
                arr = np.asarray(data[key], dtype=np.float64)
            except (TypeError, ValueError):
                raise DataError(f"{source}.{key}: expected numbers, got {data[key]!r}") from None
            if shape is not None and arr.shape != shape:
                raise DataError(f"{source}.{key}: expected shape {shape}, got {arr.shape}")
            if lengths and (arr.ndim != 1 or arr.shape[0] not in lengths):
                raise DataError(
                    f"{source}.{key}: expected a list of {' or '.join(map(str, lengths))} "
                    f"numbers, got {data[key]!r}"
                )
            if not np.all(np.isfinite(arr)):
                raise DataError(f"{source}.{key}: expected finite numbers, got {data[key]!r}")
            return arr

        size = data.get("image_size")
        if (
            not isinstance(size, list | tuple)
            or len(size) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)
        ):
            raise DataError(
                f"{source}.image_size: expected [width, height] in pixels, got {size!r}"
            )
        K1, K2 = array("K1", (3, 3)), array("K2", (3, 3))
        for key, K in (("K1", K1), ("K2", K2)):
            if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1.0:
                raise DataError(
                    f"{source}.{key}: expected positive focal lengths and K[2][2] = 1, "
                    f"got {K.tolist()!r}"
                )
        D1, D2 = array("D1", None, (4, 5, 8, 12, 14)), array("D2", None, (4, 5, 8, 12, 14))
        R, T = array("R", (3, 3)), array("T", (3,))
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise DataError(f"{source}.R: expected a rotation matrix, got {R.tolist()!r}")
        baseline = float(np.linalg.norm(T))
        if not _MIN_BASELINE_M <= baseline <= _MAX_BASELINE_M:
            raise DataError(
                f"{source}.T: expected a baseline of {_MIN_BASELINE_M}..{_MAX_BASELINE_M} m, "
                f"got {baseline:.4g} m from {T.tolist()!r}"
            )
        rectified = data.get("rectified", False)
        if not isinstance(rectified, bool):
            raise DataError(f"{source}.rectified: expected true or false, got {rectified!r}")
        rms = data.get("rms_px")
        if rms is not None and (not isinstance(rms, int | float) or isinstance(rms, bool)):
            raise DataError(f"{source}.rms_px: expected a number or null, got {rms!r}")
        return cls(
            image_size=(int(size[0]), int(size[1])),
            K1=K1,
            D1=D1,
            K2=K2,
            D2=D2,
            R=R,
            T=T,
            rectified=rectified,
            rms_px=None if rms is None else float(rms),
        )

    @classmethod
    def load(cls, path: Path) -> StereoCalibration:
        """Read and validate a calibration YAML file."""
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise DataError(f"{path}: cannot read calibration: {exc.strerror or exc}") from exc
        except yaml.YAMLError as exc:
            raise DataError(f"{path}: invalid YAML: {exc}") from exc
        return cls.from_mapping(data, source=str(path))
