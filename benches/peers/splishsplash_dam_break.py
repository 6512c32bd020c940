"""The dam break of cases/dam_break.ron with SPlisHSPlasH's DFSPH (pysplishsplash 2.19), for
`cargo xtask bench --peers`: the 1 m x 2 m column against the wall of a 4 m tank, one thread
(OMP_NUM_THREADS=1), volume-map boundaries, CFL-adaptive time step. The volume map's build is not
timed: the clock runs from the first step to the last. Prints one JSON object on stdout, as the
salva2d runner does: the cost and the front series (the leading edge of the water connected along
the floor, measured from the wall behind the column).

Usage: python3 splishsplash_dam_break.py SPACING_M [SIM_TIME_S]
"""

import glob
import json
import os
import shutil
import sys
import tempfile
import time

import numpy as np
import pysplishsplash as sph

HERE = os.path.dirname(os.path.abspath(__file__))
BACK_WALL_X = -2.0  # the scene's tank spans x in [-2, 2], floor at y = 0
SAMPLE_INTERVAL = 0.005  # s between two front samples


def unit_box():
    """The unit box mesh shipped with the wheel (its data folder lands under the prefix)."""
    for root in {sys.prefix, os.path.dirname(os.path.dirname(sph.__file__))}:
        found = glob.glob(os.path.join(root, "**", "models", "UnitBox.obj"), recursive=True)
        if found:
            return found[0]
    sys.exit("splishsplash_dam_break.py: UnitBox.obj not found beside pysplishsplash")


def connected_front(x_on_floor, gap):
    """The last of the sorted abscissae before the first gap wider than `gap`."""
    xs = np.sort(x_on_floor)
    if xs.size == 0:
        return float("-inf")
    breaks = np.nonzero(np.diff(xs) > gap)[0]
    return float(xs[breaks[0]] if breaks.size else xs[-1])


def main():
    if len(sys.argv) < 2:
        sys.exit("usage: splishsplash_dam_break.py SPACING_M [SIM_TIME_S]")
    spacing = float(sys.argv[1])
    sim_time = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
    with open(os.path.join(HERE, "dam_break_2d.json")) as f:
        scene = json.load(f)
    radius = 0.5 * spacing
    scene["Configuration"]["particleRadius"] = radius
    scene["RigidBodies"][0]["geometryFile"] = unit_box()
    work = tempfile.mkdtemp(prefix="silt_splishsplash_")
    scene_file = os.path.join(work, "dam_break_2d.json")
    with open(scene_file, "w") as f:
        json.dump(scene, f)
    base = sph.Exec.SimulatorBase()
    base.init(useGui=False, outputDir=work, sceneFile=scene_file)
    base.setValueFloat(base.STOP_AT, sim_time)
    kernel_radius = 4.0 * radius  # SPlisHSPlasH's support radius: 4 particle radii
    state = {"steps": 0, "series": [], "first": None, "last": None, "sampling": 0.0, "next": 0.0, "count": 0, "t": 0.0}

    def after_step():
        # Called after each step: the clock starts at the end of the first (the volume map is
        # built before it), and the sampling's own time is taken off.
        now = time.perf_counter()
        if state["first"] is None:
            state["first"] = now
        state["last"] = now
        state["steps"] += 1
        t = sph.TimeManager.getCurrent().getTime()
        state["t"] = t
        if t >= state["next"] or t >= sim_time - 1e-12:
            fluid = sph.Simulation.getCurrent().getFluidModel(0)
            count = fluid.numActiveParticles()
            x = np.array([fluid.getPosition(i) for i in range(count)])
            on_floor = x[x[:, 1] <= kernel_radius, 0]
            state["series"].append((t, connected_front(on_floor, kernel_radius) - BACK_WALL_X))
            state["count"] = count
            state["next"] += SAMPLE_INTERVAL
            state["sampling"] += time.perf_counter() - now

    base.setTimeStepCB(after_step)
    base.run()
    steps = state["steps"]
    # The first step is outside the clock: scale the rest up to all steps.
    measured = state["last"] - state["first"] - state["sampling"]
    wall = measured * steps / max(steps - 1, 1)
    t_end = state["t"]
    count = state["count"]
    series = state["series"]
    shutil.rmtree(work, ignore_errors=True)
    print(json.dumps({
        "solver": "SPlisHSPlasH",
        "version": "2.19.0",
        "scheme": "DFSPH",
        "spacing_m": spacing,
        "fluid_particles": count,
        "steps": steps,
        "simulated_time_s": t_end,
        "wall_seconds": wall,
        "front": series,
    }))


if __name__ == "__main__":
    main()
