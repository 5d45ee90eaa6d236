"""The solving a replay, a signature and ``acbb sweep`` do, timed in CPU; prints one JSON line.

Run by bench_model.py (f) with ``PYTHONPATH`` set to this tree or a baseline
tree, so it uses only the API both have (``reference`` where it exists).
b218 with config/defects/fig14.yaml at 2000 rpm, Fx = Fy = 200 N, Fz = 1000 N:

* ``batch``: 30 batches of 100 steps at 100 Hz (the cage turns by the nominal
  cage speed over 10 ms a step), the load of every step 200/200/1000 N times
  (1 + 1e-4 x a standard normal number), each batch warm-started from the
  last step of the one before (as the replay does) and, where the solver
  takes one, from the signature at the nominal load (as the replay's core
  does); per step.
* ``signature``: 13 signatures (360 steps over one pitch) at loads rising by
  6 % each (just over the monitor's 5 % signature tolerance), each given a
  solution at its load as ``initial`` (the monitor's previous cycle) and,
  where taken, the previous signature's sweep as ``reference``; in total.
* ``sweep``: the 3600-step sweep of ``acbb sweep --cage-angle-deg 0:36:3600``
  (0 to 36 deg); ``sweep_turn``: 3600 steps of 0.1 deg (one turn, 16 pitches).
"""

import inspect
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import acbb_ros
from acbb_ros.model.bearing import load_bearing, read_yaml
from acbb_ros.model.defect import defect_from_mapping
from acbb_ros.model.kinematics import nominal_cage_speed
from acbb_ros.model.signature import defect_signature
from acbb_ros.model.solver import BearingModel, Load
from acbb_ros.units import RPM

LOAD = np.array([200.0, 200.0, 1000.0, 0.0, 0.0])
SPEED = 2000 * RPM
REPEATS = 3
#: Relative load noise of the replay-like batches (the rig bag's load varies by ~2e-4 per cycle).
NOISE = 1e-4


def cpu(work):
    """Median CPU time [s] of ``work()`` over REPEATS runs, and its last result."""
    times = []
    for _ in range(REPEATS):
        start = time.process_time()
        result = work()
        times.append(time.process_time() - start)
    return statistics.median(times), result


def main():
    root = Path(acbb_ros.__file__).resolve().parent.parent
    defect = defect_from_mapping(read_yaml(root / 'config' / 'defects' / 'fig14.yaml'))
    model = BearingModel(load_bearing('b218'), defect)
    takes_reference = 'reference' in inspect.signature(model.solve_batch).parameters
    load = Load(*LOAD.tolist())
    first = model.solve(load, SPEED, 0.0)
    signature = defect_signature(model, load, SPEED, initial=first)
    reference = {'reference': signature.sweep} if takes_reference else {}
    rng = np.random.default_rng(7)
    batches, steps = 30, 100
    cage_step = nominal_cage_speed(model.bearing, SPEED) * 0.01
    cage = np.mod(np.arange(batches * steps) * cage_step, 2 * math.pi).reshape(batches, steps)
    loads = LOAD * (1 + NOISE * rng.standard_normal((batches, steps, 1)))
    loads[..., 3:] = 0.0

    def replay_batches():
        initial, results = first, []
        for k in range(batches):
            result = model.solve_batch(loads[k], SPEED, cage[k], initial=initial, **reference)
            initial = result.step(steps - 1)
            results.append(result)
        return results

    # The monitor's previous solution when a signature is due: at the new load (solved
    # beforehand, not timed).
    signature_loads = [Load(*(LOAD * 1.06**k).tolist()) for k in range(13)]
    latest = [model.solve(at, SPEED, 0.3) for at in signature_loads]

    def signatures():
        previous, out = None, []
        for at, initial in zip(signature_loads, latest, strict=True):
            extra = {'reference': previous.sweep} if takes_reference and previous else {}
            previous = defect_signature(model, at, SPEED, initial=initial, **extra)
            out.append(previous)
        return out

    def sweep():
        return model.sweep(load, SPEED, np.radians(np.linspace(0.0, 36.0, 3600)))

    def sweep_turn():
        return model.sweep(load, SPEED, np.radians(np.arange(3600) * 0.1))

    batch_time, results = cpu(replay_batches)
    signature_time, sigs = cpu(signatures)
    sweep_time, swept = cpu(sweep)
    turn_time, _ = cpu(sweep_turn)
    print(
        json.dumps(
            {
                'batch_us_per_step': 1e6 * batch_time / (batches * steps),
                'batch_evaluations': float(np.mean([r.iterations.mean() for r in results])),
                'batch_converged': all(r.all_converged for r in results),
                'signature_s': signature_time,
                'signature_converged': all(s.converged for s in sigs),
                'sweep_s': sweep_time,
                'sweep_turn_s': turn_time,
                'sweep_evaluations': float(swept.iterations.mean()),
                'sweep_converged': swept.all_converged,
                # for the comparison of the two trees' results
                'batch_displacement': results[-1].displacement[::10].tolist(),
                'batch_stiffness_zz': results[-1].stiffness[:, 2, 2].tolist(),
                'signature_stiffness': sigs[-1].stiffness_diagonal[::10].tolist(),
                'sweep_stiffness_zz': swept.stiffness[:, 2, 2].tolist(),
                'sweep_force_inner': swept.force_inner[::10].tolist(),
            }
        )
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
