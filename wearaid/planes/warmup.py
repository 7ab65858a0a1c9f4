"""Compile the planar detector's kernels before a frame needs them.

numba compiles each kernel of ``_kernels.py`` on its first call and caches it on disk
(``NUMBA_CACHE_DIR``, else beside the sources; a cache is dropped when the source file
changes). From a cold cache that took about 25 s here, spread over the first frames that reach
each kernel: 24 s on the first frame, then 0.2 s on the first drop-off and 0.8 s on the first
flight up. A daemon compiling mid-walk is blind that long. :func:`warm_up_kernels` runs three
rendered frames whose geometry reaches every kernel (``tests/test_planes_warmup.py`` checks that
no later frame, of either method, with or without an IMU, compiles anything more); with a warm
cache it takes about a second.

    python -m wearaid.planes.warmup      # once per machine: scripts/setup and deploy/install.sh
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace

import numba

from wearaid.depth import _kernels as _depth_kernels
from wearaid.planes import _kernels

#: (scenario, walk time): a street with a pole, a box and a wall (most kernels), a drop-off
#: (the void's columns) and a flight up (the flight's cast and plateaus).
WARM_UP_FRAMES = (("cluttered_street", 0.5), ("ledge_drop_off", 2.8), ("stairs_up", 3.5))

#: Kernels compiled into the kernels that call them, never called from Python.
CALLEES = frozenset({"add_to_sums", "solve_sums", "_find", "_union"})


def kernels() -> dict[str, numba.core.registry.CPUDispatcher]:
    """The compiled kernels of the depth stage and the planar detector, by name."""
    return {name: fn for module in (_depth_kernels, _kernels) for name, fn in vars(module).items()
            if isinstance(fn, numba.core.registry.CPUDispatcher)}


def warm_up_kernels() -> float:
    """Compile (or load from the cache) every kernel the planar detector calls; seconds taken.

    The frames are the simulator's defaults through the default depth stage and the tensor
    voting method (its kernels include ransac's), whatever a daemon is configured with: a
    kernel's compiled form depends on its argument types, not on settings.
    """
    from wearaid.depth.alignment import AlignmentState
    from wearaid.depth.config import DepthConfig
    from wearaid.depth.stereo import DepthStage
    from wearaid.planes.config import PlanesConfig
    from wearaid.planes.detector import detect_planes
    from wearaid.sim.config import SimConfig
    from wearaid.sim.render import renderer_for, rig_calibration
    from wearaid.sim.scenario import load_scenario

    t0 = time.monotonic()
    sim = SimConfig()
    planes = replace(PlanesConfig(), method="tensor_voting")
    stage = DepthStage(rig_calibration(sim), DepthConfig())
    for name, t_s in WARM_UP_FRAMES:
        scenario = load_scenario(name)
        rendered = renderer_for(scenario, sim).render(t_s, 0)
        depth = stage.process(rendered.left, rendered.right, alignment=AlignmentState(),
                              measure=True)
        detect_planes(depth.points, planes, rendered.up_imu, K=depth.K,
                      expected_camera_height_m=sim.camera_height_m, image=depth.left)
    return time.monotonic() - t0


def main() -> int:
    """Warm the kernels, saying so on stderr; the exit status."""
    print("warm-up: loading the planar detector's compiled kernels (compiling them the first "
          "time on a machine: about half a minute) ...", file=sys.stderr)
    took = warm_up_kernels()
    ready = sum(1 for name, fn in kernels().items() if fn.signatures or name in CALLEES)
    print(f"warm-up: {ready} of {len(kernels())} kernels ready in {took:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
