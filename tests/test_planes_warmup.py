"""The kernels' warm-up reaches every kernel: no later frame compiles anything."""

from __future__ import annotations

import dataclasses

from wearaid.config import CONFIG_DIR, load_config
from wearaid.depth.alignment import AlignmentState
from wearaid.depth.stereo import DepthStage
from wearaid.planes.detector import detect_planes
from wearaid.planes.warmup import CALLEES, kernels, warm_up_kernels
from wearaid.sim.render import renderer_for, rig_calibration
from wearaid.sim.scenario import load_scenario

CONFIG = load_config(CONFIG_DIR / "sim.yaml")

#: Frames none of the warm-up's: a flight down, a curb crossed obliquely, a box, a step up.
OTHER_FRAMES = (("stairs_down_5", 6.5), ("curb_down_oblique", 2.8), ("box_obstacle", 2.0),
                ("step_up", 2.8))


def test_after_the_warm_up_no_frame_compiles_a_kernel() -> None:
    warm_up_kernels()
    compiled = {name: len(fn.signatures) for name, fn in kernels().items()}
    assert len(compiled) >= 20
    assert {name for name, n in compiled.items() if n == 0} <= CALLEES
    stage = DepthStage(rig_calibration(CONFIG.sim), CONFIG.depth)
    for name, t_s in OTHER_FRAMES:
        rendered = renderer_for(load_scenario(name), CONFIG.sim).render(t_s, 1)
        depth = stage.process(rendered.left, rendered.right, alignment=AlignmentState(),
                              measure=True)
        for method in ("tensor_voting", "ransac"):
            planes = dataclasses.replace(CONFIG.planes, method=method)
            # with the IMU's up and the camera's intrinsics, and with neither
            detect_planes(depth.points, planes, rendered.up_imu, K=depth.K)
            detect_planes(depth.points, planes, None)
    after = {name: len(fn.signatures) for name, fn in kernels().items()}
    assert after == compiled
