"""The pair's row misalignment: simulated, measured, undone, and tracked over a stream."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from numpy.typing import NDArray

from wearaid.capture.base import StereoFrame
from wearaid.config import load_config
from wearaid.depth.alignment import (
    AlignmentState,
    RowAlignment,
    measure_row_alignment,
    undo_row_alignment,
    update_alignment,
)
from wearaid.depth.stereo import DepthResult, DepthStage
from wearaid.errors import ConfigError
from wearaid.evaluate.depth import _real_pair
from wearaid.evaluate.planes import evaluate_frames, frame_from_file
from wearaid.pipeline import Pipeline
from wearaid.sim.config import SimConfig
from wearaid.sim.render import RenderedFrame, renderer_for, rig_calibration
from wearaid.sim.scenario import load_scenario, parse_scenario
from wearaid.sim.walker import camera_pose

CONFIG = load_config(Path(__file__).resolve().parents[1] / "config" / "sim.yaml")


def _turned(pitch: float = 0.0, yaw: float = 0.0, roll: float = 0.0) -> SimConfig:
    noise = dataclasses.replace(CONFIG.sim.noise, right_misalignment_deg=(pitch, yaw, roll))
    return dataclasses.replace(CONFIG.sim, noise=noise)


def _render(sim: SimConfig, name: str = "stairs_up", t_s: float = 2.0) -> RenderedFrame:
    return renderer_for(load_scenario(name), sim).render(t_s, 0)


def _stage() -> DepthStage:
    return DepthStage(rig_calibration(CONFIG.sim), CONFIG.depth)


def _disparity_error(result: DepthResult, truth: RenderedFrame, stage: DepthStage) -> (
    tuple[float, float]
):
    """Median disparity error (px) and the share of pixels matched, within 4 m."""
    near = truth.depth < 4.0
    error = (result.disparity - float(stage.K[0, 0] * stage.baseline_m) / truth.depth)[near]
    known = np.isfinite(error)
    return float(np.median(error[known])), float(known.mean())


@pytest.mark.parametrize(("pitch", "roll"), [(0.3, 0.0), (0.0, -0.3), (0.2, 0.25)])
def test_a_turned_right_camera_is_measured_to_hundredths_of_a_degree(
    pitch: float, roll: float
) -> None:
    stage = _stage()
    frame = _render(_turned(pitch=pitch, roll=roll, yaw=0.05))  # yaw is invisible in rows
    measured = stage.measure_alignment(frame.left, frame.right)
    assert measured is not None
    assert measured.matches >= 200
    assert measured.pitch_deg == pytest.approx(pitch, abs=0.03)
    assert measured.roll_deg == pytest.approx(roll, abs=0.04)
    # the largest vertical offset (a 0.3 degree pitch: 1.3 px; a roll: 0.8 px at the corners)
    truth = RowAlignment(pitch, roll, matches=0, residual_px=0.0)
    assert measured.worst_offset_px(stage.K, (320, 240)) == pytest.approx(
        truth.worst_offset_px(stage.K, (320, 240)), abs=0.15)


def test_an_aligned_pair_measures_near_zero_and_is_left_as_it_is() -> None:
    stage = _stage()
    frame = _render(CONFIG.sim)
    measured = stage.measure_alignment(frame.left, frame.right)
    assert measured is not None
    assert abs(measured.pitch_deg) < 0.02 and abs(measured.roll_deg) < 0.04
    result = stage.process(frame.left, frame.right, alignment=AlignmentState(), measure=True)
    assert result.alignment is not None and result.alignment.correction is None
    plain = stage.process(frame.left, frame.right)
    np.testing.assert_array_equal(result.disparity, plain.disparity)


def test_a_yawed_right_camera_adds_its_angle_to_every_disparity() -> None:
    """The simulator's yaw: f * tan(yaw) more disparity everywhere (here 0.43 px), which no
    row alignment can see."""
    stage = _stage()
    ideal, yawed = _render(CONFIG.sim, "curb_up", 1.0), _render(_turned(yaw=0.1), "curb_up", 1.0)
    base, _ = _disparity_error(stage.process(ideal.left, ideal.right), ideal, stage)
    turned, _ = _disparity_error(stage.process(yawed.left, yawed.right), yawed, stage)
    expected = float(stage.K[0, 0]) * math.tan(math.radians(0.1))
    assert turned - base == pytest.approx(expected, abs=0.08)
    measured = stage.measure_alignment(yawed.left, yawed.right)
    assert measured is not None and measured.worst_offset_px(stage.K, (320, 240)) < 0.25


def test_undoing_a_roll_restores_the_matchers_disparities() -> None:
    """A 0.4 degree roll shifts rows sideways by up to 0.8 px (the ground's disparity biased
    by -0.5 px); undone, the bias is the aligned pair's again."""
    stage = _stage()
    ideal, rolled = _render(CONFIG.sim, "curb_up", 1.0), _render(_turned(roll=0.4), "curb_up", 1.0)
    base, base_known = _disparity_error(stage.process(ideal.left, ideal.right), ideal, stage)
    raw, _ = _disparity_error(stage.process(rolled.left, rolled.right), rolled, stage)
    fixed_result = stage.process(rolled.left, rolled.right, alignment=AlignmentState(),
                                 measure=True)
    fixed, fixed_known = _disparity_error(fixed_result, rolled, stage)
    assert abs(raw - base) > 0.3
    assert abs(fixed - base) < 0.05
    assert fixed_known >= base_known - 0.005
    assert fixed_result.alignment is not None
    assert fixed_result.alignment.correction is not None
    assert fixed_result.alignment.correction.roll_deg == pytest.approx(0.4, abs=0.04)


def test_undoing_a_pitch_gets_back_the_points_it_cost() -> None:
    stage = _stage()
    ideal, pitched = _render(CONFIG.sim, "curb_up", 1.0), _render(_turned(pitch=0.4), "curb_up",
                                                                   1.0)
    _, base_known = _disparity_error(stage.process(ideal.left, ideal.right), ideal, stage)
    _, raw_known = _disparity_error(stage.process(pitched.left, pitched.right), pitched, stage)
    _, fixed_known = _disparity_error(
        stage.process(pitched.left, pitched.right, alignment=AlignmentState(), measure=True),
        pitched, stage)
    assert raw_known < base_known - 0.01
    assert fixed_known >= base_known - 0.003


def _measurement(pitch: float, roll: float = 0.0) -> RowAlignment:
    return RowAlignment(pitch, roll, matches=100, residual_px=0.1)


def test_a_stream_corrects_by_the_median_of_its_latest_measurements() -> None:
    cfg = dataclasses.replace(CONFIG.depth, align_history=3)
    K = rig_calibration(CONFIG.sim).K1
    state = AlignmentState()
    for pitch in (0.30, 0.32, 5.0):  # one wild measurement does not move the median far
        state = update_alignment(state, _measurement(pitch), K, (320, 240), cfg)
    assert state.correction is not None and state.correction.pitch_deg == pytest.approx(0.32)
    state = update_alignment(state, None, K, (320, 240), cfg)  # nothing measured: unchanged
    assert state.correction is not None and state.correction.pitch_deg == pytest.approx(0.32)
    for pitch in (0.01, 0.02):  # the rig settled back (only the latest 3 count)
        state = update_alignment(state, _measurement(pitch), K, (320, 240), cfg)
    assert len(state.measured) == 3
    assert state.correction is None and not state.misaligned  # 0.02 deg: 0.09 px, not applied


def test_a_rig_turned_beyond_repair_is_reported_and_not_corrected() -> None:
    K = rig_calibration(CONFIG.sim).K1
    state = AlignmentState()
    for _ in range(3):
        state = update_alignment(state, _measurement(0.1, roll=1.6), K, (320, 240), CONFIG.depth)
    assert state.misaligned and state.correction is None


def test_a_stream_measures_on_its_first_frame_and_every_align_every_frames() -> None:
    sim = _turned(pitch=0.3)
    config = dataclasses.replace(CONFIG, sim=sim,
                                 depth=dataclasses.replace(CONFIG.depth, align_every_frames=3))
    pipeline = Pipeline(rig_calibration(sim), config)
    renderer = renderer_for(load_scenario("step_up"), sim)
    measured_on = []
    for index in range(5):
        frame = renderer.render(index / 15.0, 0)
        result = pipeline.process(StereoFrame(left=frame.left, right=frame.right, index=index,
                                              t_s=index / 15.0, source_t_s=index / 15.0,
                                              up=frame.up_imu))
        if result.depth.alignment_measured is not None:
            measured_on.append(index)
        assert result.depth.alignment is not None
        correction = result.depth.alignment.correction
        assert correction is not None and correction.pitch_deg == pytest.approx(0.3, abs=0.03)
    assert measured_on == [0, 3]
    assert len(pipeline.state.alignment.measured) == 2


def test_bad_alignment_settings_name_the_key(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("extends: " + str(Path(__file__).resolve().parents[1] / "config" / "sim.yaml")
                    + "\ndepth:\n  align_history: 0\nsim:\n  noise:\n"
                    "    right_misalignment_deg: [0.1, 'up', 0.0]\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert "depth.align_history" in str(err.value) and "0" in str(err.value)
    assert "sim.noise.right_misalignment_deg" in str(err.value) and "'up'" in str(err.value)


def test_a_real_street_pair_turned_after_calibration_is_measured_and_restored(
    shared_data: Path,
) -> None:
    """KITTI 2012 000070 (a real, rectified street pair; ../shared/data), its right image
    resampled as a right camera pitched 0.15 degrees would see it (1.9 px at f = 719 px):
    the pitch is measured to 0.02 degrees, and undone the matcher's bad pixels are those of the
    pair as given, where the turn had doubled them."""
    kitti = shared_data / "kitti2012_000070"
    if not (kitti / "image_0").is_dir():
        pytest.skip(f"KITTI 000070 not present in {shared_data}")
    left = cv2.imread(str(kitti / "image_0" / "000070_10.png"), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(str(kitti / "image_1" / "000070_10.png"), cv2.IMREAD_GRAYSCALE)
    raw = cv2.imread(str(kitti / "disp_noc" / "000070_10.png"), cv2.IMREAD_UNCHANGED)
    truth = raw.astype(np.float64) / 256.0
    truth[raw == 0] = np.nan
    K = np.array([[718.856, 0.0, 607.1928], [0.0, 718.856, 185.2157], [0.0, 0.0, 1.0]])
    given = measure_row_alignment(left, right, K, CONFIG.depth)
    assert given is not None and abs(given.pitch_deg) < 0.02  # KITTI's own residual is small
    turn = math.radians(0.15)
    to_turned = K @ np.array([[1.0, 0.0, 0.0], [0.0, math.cos(turn), -math.sin(turn)],
                              [0.0, math.sin(turn), math.cos(turn)]]) @ np.linalg.inv(K)
    turned = cv2.warpPerspective(right, to_turned, (right.shape[1], right.shape[0]),
                                 flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                 borderMode=cv2.BORDER_REPLICATE)
    measured = measure_row_alignment(left, turned, K, CONFIG.depth)
    assert measured is not None
    assert measured.pitch_deg - given.pitch_deg == pytest.approx(0.15, abs=0.02)
    restored = undo_row_alignment(turned, measured, K)

    def bad(image: NDArray[np.uint8]) -> float:
        entry = _real_pair("kitti", left, image, truth, 718.856, 0.53716, 0.0, 0.5, CONFIG)
        return float(entry["bad_pixel_rate"])

    as_given, as_turned, as_restored = bad(right), bad(turned), bad(restored)
    assert as_turned > 1.6 * as_given
    assert as_restored < as_given + 0.006


def test_eval_planes_reports_and_undoes_a_recorded_pairs_misalignment(tmp_path: Path) -> None:
    """A labelled frame file holding only the pair (as a recording would), its right camera
    pitched 0.3 degrees: `eval planes` measures the turn, undoes it, and says so."""
    sim = _turned(pitch=0.3)
    frame = _render(sim, "curb_up", 1.0)
    path = tmp_path / "recorded.npz"
    np.savez(path, left=frame.left, right=frame.right, labels=frame.labels,
             K=rig_calibration(sim).K1, baseline_m=np.float64(sim.rig.baseline_m),
             up=frame.up_imu)
    report = evaluate_frames(iter([frame_from_file(path, CONFIG)]), CONFIG, ["tensor_voting"],
                             None)
    turn = report["frames"][0]["row_alignment"]
    assert turn["pitch_deg"] == pytest.approx(0.3, abs=0.03) and turn["corrected"]
    assert report["summary"]["row_alignment"]["frames_corrected"] == 1
    plain = dataclasses.replace(CONFIG, depth=dataclasses.replace(CONFIG.depth,
                                                                  align_rows=False))
    as_given = evaluate_frames(iter([frame_from_file(path, plain)]), plain, ["tensor_voting"],
                               None)
    assert "row_alignment" not in as_given["frames"][0]
    undone = report["frames"][0]["tensor_voting"]["misclassification"]
    # measured: 0.042 undone, 0.063 as given
    assert undone < as_given["frames"][0]["tensor_voting"]["misclassification"] - 0.01


def test_a_right_camera_exposing_late_sees_the_head_turned() -> None:
    """sim.noise.right_delay_ms: the right camera exposes 10 ms after the left while the head
    scans (a walker standing still, turning the head about the vertical). In the camera's
    frame, pitched 30 degrees down, that turn is a yaw (every disparity grows by the focal
    length times it) and a roll (half as large: sin 30 degrees), which the rows show."""
    mapping = yaml.safe_load((Path(__file__).resolve().parents[1] / "wearaid" / "sim"
                              / "scenarios" / "curb_up.yaml").read_text(encoding="utf-8"))
    mapping["walk"]["speed_mps"] = 0.0
    mapping["walk"]["head"] = {"yaw_deg": 20.0}
    scenario = parse_scenario(mapping, "standing")
    late = dataclasses.replace(
        CONFIG.sim, noise=dataclasses.replace(CONFIG.sim.noise, right_delay_ms=10.0))
    stage = _stage()
    shifts = []
    for t_s in (0.5, 1.5, 2.5):
        before = camera_pose(scenario, t_s, CONFIG.sim)[:3, :3]
        after = camera_pose(scenario, t_s + 0.010, CONFIG.sim)[:3, :3]
        turn = before.T @ after  # the late camera's axes in the left one's frame
        yaw = math.atan2(turn[0, 2], turn[2, 2])
        synced = renderer_for(scenario, CONFIG.sim).render(t_s, 0)
        delayed = renderer_for(scenario, late).render(t_s, 0)
        base, _ = _disparity_error(stage.process(synced.left, synced.right), synced, stage)
        moved, _ = _disparity_error(stage.process(delayed.left, delayed.right), delayed, stage)
        expected = float(stage.K[0, 0]) * math.tan(yaw)
        shifts.append((moved - base, expected))
        assert moved - base == pytest.approx(expected, abs=0.08)
        rows = stage.measure_alignment(delayed.left, delayed.right)
        assert rows is not None
        assert rows.roll_deg == pytest.approx(math.degrees(math.atan2(turn[1, 0], turn[0, 0])),
                                              abs=0.03)
        assert abs(rows.pitch_deg) < 0.03
    assert max(abs(e) for _, e in shifts) > 0.2  # the head did turn enough to tell


def test_a_stream_tries_every_frame_until_a_measurement_succeeds() -> None:
    """A first frame with nothing to follow (a blank view: no corners) is measured again on
    the next frame, not align_every_frames later; then the interval counts from the success."""
    sim = _turned(pitch=0.3)
    config = dataclasses.replace(CONFIG, sim=sim,
                                 depth=dataclasses.replace(CONFIG.depth, align_every_frames=3))
    pipeline = Pipeline(rig_calibration(sim), config)
    renderer = renderer_for(load_scenario("step_up"), sim)
    blank = np.full((240, 320), 128, dtype=np.uint8)
    succeeded = []
    for index in range(6):
        frame = renderer.render(index / 15.0, 0)
        left, right = (blank, blank) if index == 0 else (frame.left, frame.right)
        result = pipeline.process(StereoFrame(left=left, right=right, index=index,
                                              t_s=index / 15.0, source_t_s=index / 15.0,
                                              up=frame.up_imu))
        if result.depth.alignment_measured is not None:
            succeeded.append(index)
    assert succeeded == [1, 4]
    assert pipeline.state.alignment.correction is not None
    assert pipeline.state.alignment.correction.pitch_deg == pytest.approx(0.3, abs=0.03)
