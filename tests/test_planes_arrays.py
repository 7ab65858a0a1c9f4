"""The planes stage's fast array helpers give numpy's own answers."""

from __future__ import annotations

import numpy as np
import pytest

from wearaid.planes.arrays import gather, median, percentiles


def _cloud(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(24, 32, 3)).astype(np.float32)
    points[rng.random((24, 32)) < 0.3] = np.nan
    return points


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gather_is_fancy_indexing_by_mask_and_by_index(seed: int) -> None:
    points = _cloud(seed)
    mask = np.isfinite(points[..., 2]) & (points[..., 0] > 0.2)
    assert mask.sum() > 50
    np.testing.assert_array_equal(gather(points, mask), points[mask])
    idx = np.flatnonzero(mask)[::3][::-1]  # any order, any subset
    np.testing.assert_array_equal(gather(points, idx), points.reshape(-1, 3)[idx])
    assert gather(points, np.zeros((24, 32), dtype=bool)).shape == (0, 3)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n", [1, 2, 3, 10, 999, 25_000])
def test_percentiles_and_median_are_numpys(dtype: type, n: int) -> None:
    rng = np.random.default_rng(n)
    values: np.ndarray = (rng.standard_normal(n) * 3.0 + 1.0).astype(dtype)
    # numpy interpolates float32 in float32, these in float64: they agree to float32 rounding
    tol = 1e-6 if dtype is np.float32 else 1e-12
    for qs in ([5.0, 95.0], [2.0, 98.0], [5.0], [95.0], [0.0, 50.0, 100.0]):
        got = percentiles(values, qs)
        want = np.percentile(values, qs)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=tol, atol=tol)
    assert median(values) == pytest.approx(float(np.median(values)), rel=tol, abs=tol)
    assert isinstance(median(values), float)


def test_median_of_an_even_count_is_the_mean_of_the_middle_two() -> None:
    assert median(np.array([4.0, 1.0, 3.0, 2.0])) == 2.5
    assert percentiles(np.array([4.0, 1.0, 3.0, 2.0]), [50.0])[0] == 2.5
    assert percentiles(np.array([0.0, 10.0]), [5.0, 95.0]).tolist() == pytest.approx([0.5, 9.5])
