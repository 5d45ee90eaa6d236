"""Timing of the bearing model at the paper's operating point, against a plain baseline.

b218 at 2000 rpm, Fx = Fy = 200 N, Fz = 1000 N, with the default defect
(config/defects/fig14.yaml). Prints, each as a median of repeated runs:

(a) a cold single solve with stiffness (fresh solves at different cage angles);
(b) a warm-started single solve: each solve starts from the previous solution,
    one cage step of 0.1 deg earlier (what the live node does at 100 Hz);
(c) a sweep of 3600 cage positions (one revolution at 0.1 deg) with the
    stiffness at every step;
(d) the same sweep by a straightforward baseline, as a typical research code
    would write it: nested ``scipy.optimize.root`` on the equations of
    docs/model.md §4 and §7 (eqs. 17-22), ball by ball. The outer root
    solves the 5 ring equations; its residual function solves the 4 equations
    of each ball with its own root, warm-started from that ball's previous
    solution; the stiffness is the central finite difference of the ring
    reaction. The baseline is timed on a subset of evenly spaced steps and its
    mean time per step is extrapolated to 3600 steps. Each timed step is
    warm-started from the equilibrium 0.1 deg before it, as in a real 0.1 deg
    sweep. Its diagonal stiffness is compared with the model's at those steps;
(e) the ratio of (d) to (c);
(f) the solving of a replay, its signatures and ``acbb sweep``
    (benchmarks/_solver_workload.py: replay-like 100-step batches per step,
    13 signature sweeps, the 3600-step sweeps of ``acbb sweep --cage-angle-deg
    0:36:3600`` and of one turn at 0.1 deg; CPU time) in this tree and in
    the tree before the solver speed work (commit SOLVER_BASELINE), run
    alternately in child processes, with the largest difference of their
    results.

Run: ``python benchmarks/bench_model.py`` (``./run bench`` runs every benchmark).
The machine is shared: figures are noisy, ratios measured in one run are the
meaningful numbers. This is not a test; nothing here asserts a time.
"""

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import scipy
from scipy.optimize import root

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import _baseline  # noqa: E402 (benchmarks/ on the path first)

from acbb_ros.model.bearing import load_bearing, read_yaml
from acbb_ros.model.defect import defect_from_mapping
from acbb_ros.model.hertz import ContactStiffnessTable
from acbb_ros.model.kinematics import outer_control_speeds
from acbb_ros.model.solver import BearingModel, Load
from acbb_ros.units import RPM

ROOT = Path(__file__).resolve().parent.parent

LOAD = Load(fx=200.0, fy=200.0, fz=1000.0)  # the paper's operating point for b218
SPEED = 2000 * RPM
STEP = math.radians(0.1)  # cage step of the sweep and the live node
SWEEP_STEPS = 3600  # one revolution at 0.1 deg
MM_TO_M = 1e-3

#: main before the solver speed work of issue 11's second session (phase-table
#: starts, cheaper per-step results): what (f) compares with.
SOLVER_BASELINE = '9f8addf'
#: Runs of each tree in (f), alternating (each run takes the median of 3 inside).
SOLVER_RUNS = 3

# Baseline settings. Its equations are in the paper's units (mm, N, N mm).
# root's default method 'hybr' (MINPACK) with tolerance 1e-12 on the
# relative change of the unknowns: the ball solves must be tight, or their
# error shows in the finite-difference stiffness.
BASELINE_TOLERANCE = 1e-12
# Central-difference steps of the stiffness [mm, rad]: about 5e-4 of the Hertz
# deflections (~2 um), so that truncation (~1e-7 relative) and the ball
# solves' residual error (~1e-13 mm, ~1e-7 relative of the force change) are
# both small.
BASELINE_FD_STEPS = np.array([1e-6, 1e-6, 1e-6, 1e-8, 1e-8])
# From N/mm and N mm/rad (baseline) to the model's N/m and N m/rad.
DIAGONAL_TO_SI = np.array([1e3, 1e3, 1e3, 1e-3, 1e-3])


class NestedRootBaseline:
    """The 5-DOF model written plainly: scalar equations, scipy root within scipy root.

    Same physics as the model (docs/model.md §3-§7): groove-centre distances with the
    defect drop (eq. 14), the ball equations (17-19) with K_Hertz at the
    current angle, F_c and M_g from the outer-control kinematics (eq. 21),
    the ring equations (22). The Hertz constant K(cos alpha) and the
    kinematics are the package's own functions, so the numbers are the same;
    the structure of the solution is what differs.
    """

    def __init__(self, model, load, speed):
        b, o = model.bearing, model.options
        mm = 1e3
        self.model = model
        self.d = b.ball_diameter * mm
        self.ri0 = (b.inner_groove_radius - b.ball_radius) * mm  # rho_i at zero deflection
        self.ro0 = (b.outer_groove_radius - b.ball_radius) * mm
        self.a0 = b.groove_centre_distance * mm
        self.alpha0 = b.free_contact_angle
        self.rp = b.inner_groove_locus_radius * mm
        self.zp = b.inner_groove_locus_offset * mm if o.include_zp else 0.0
        self.gamma = b.ball_diameter / b.pitch_diameter
        self.n = b.ball_count
        k_inner = ContactStiffnessTable(b, 'inner', o.hertz)
        k_outer = ContactStiffnessTable(b, 'outer', o.hertz)
        self.k_inner = lambda c: k_inner(c) * MM_TO_M**1.5  # N/m^1.5 -> N/mm^1.5
        self.k_outer = lambda c: k_outer(c) * MM_TO_M**1.5
        self.mass, self.inertia, self.dm = b.ball_mass, b.ball_inertia, b.pitch_diameter
        self.gyro_sign = o.gyro_sign
        self.omega = speed
        self.load = np.array([load.fx, load.fy, load.fz, load.mx * mm, load.my * mm])
        self.drop_radial = o.drop_direction == 'radial'

    def ball_residual(self, x, ar, az):
        xr, xz, di, do = x
        rho_i, rho_o = self.ri0 + di, self.ro0 + do
        cos_i, sin_i = (ar - xr) / rho_i, (az - xz) / rho_i
        cos_o, sin_o = xr / rho_o, xz / rho_o
        q_i = self.k_inner(cos_i) * math.copysign(abs(di) ** 1.5, di)
        q_o = self.k_outer(cos_o) * math.copysign(abs(do) ** 1.5, do)
        orbit, spin, sin_pitch = outer_control_speeds(cos_i, sin_i, cos_o, sin_o, self.gamma)
        w_m, w_r = orbit * self.omega, spin * self.omega
        centrifugal = 0.5 * self.mass * self.dm * w_m**2  # N
        gyro = self.gyro_sign * self.inertia * w_r * w_m * sin_pitch * 1e3 / self.d  # M_g / D [N]
        return [
            (ar - xr) ** 2 + (az - xz) ** 2 - rho_i**2,
            xr**2 + xz**2 - rho_o**2,
            q_o * cos_o - q_i * cos_i - centrifugal + 2 * gyro * sin_o,
            q_o * sin_o - q_i * sin_i - 2 * gyro * cos_o,
        ]

    def start_balls(self, u, phi, drop):
        """Collinear guess of every ball (docs/model.md §9.3); only for the first step."""
        balls = []
        for j in range(self.n):
            ar, az = self.grooves(u, phi[j], drop[j])
            dist = math.hypot(ar, az)
            approach = (dist - self.a0) / 2
            rho_o = self.ro0 + approach
            balls.append(np.array([rho_o * ar / dist, rho_o * az / dist, approach, approach]))
        return balls

    def grooves(self, u, phi, drop):
        c, s = math.cos(phi), math.sin(phi)
        tau = u[3] * s - u[4] * c
        ar = self.a0 * math.cos(self.alpha0) + u[0] * c + u[1] * s - self.zp * tau
        az = self.a0 * math.sin(self.alpha0) + u[2] + self.rp * tau
        if self.drop_radial:
            return ar - drop, az
        return ar - drop * math.cos(self.alpha0), az - drop * math.sin(self.alpha0)

    def reaction(self, u, phi, drop, balls):
        """Ring reaction of all balls at ring displacement u; updates ``balls`` (warm starts)."""
        total = np.zeros(5)
        for j in range(self.n):
            ar, az = self.grooves(u, phi[j], drop[j])
            sol = root(self.ball_residual, balls[j], args=(ar, az), tol=BASELINE_TOLERANCE)
            balls[j] = sol.x
            xr, xz, di, _ = sol.x
            rho_i = self.ri0 + di
            cos_i, sin_i = (ar - xr) / rho_i, (az - xz) / rho_i
            q_i = self.k_inner(cos_i) * math.copysign(abs(di) ** 1.5, di)
            c, s = math.cos(phi[j]), math.sin(phi[j])
            arm = q_i * (self.rp * sin_i - self.zp * cos_i)
            total += [q_i * cos_i * c, q_i * cos_i * s, q_i * sin_i, arm * s, -arm * c]
        return total

    def solve(self, cage_angle, u, balls):
        """Ring equilibrium and diagonal stiffness at one cage angle.

        Warm-started from u, balls.
        """
        phi = cage_angle + 2 * np.pi * np.arange(self.n) / self.n
        drop = self.model.defect_drop(phi) * 1e3
        sol = root(
            lambda v: self.load - self.reaction(v, phi, drop, balls), u, tol=BASELINE_TOLERANCE
        )
        u = sol.x
        diagonal = np.empty(5)
        for k, h in enumerate(BASELINE_FD_STEPS):
            plus, minus = u.copy(), u.copy()
            plus[k] += h
            minus[k] -= h
            trial = [b.copy() for b in balls]
            f_plus = self.reaction(plus, phi, drop, trial)
            trial = [b.copy() for b in balls]
            f_minus = self.reaction(minus, phi, drop, trial)
            diagonal[k] = (f_plus[k] - f_minus[k]) / (2 * h)
        return u, diagonal, sol.success


def machine_line():
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else os.cpu_count()
    return f'{platform.system()} {platform.machine()}, {cpu}, nproc {usable}'


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--cold', type=int, default=20, help='cold solves (a)')
    parser.add_argument('--warm', type=int, default=3600, help='warm solves (b), 0.1 deg apart')
    parser.add_argument('--sweeps', type=int, default=5, help='repeats of the 3600-step sweep (c)')
    parser.add_argument(
        '--baseline-steps', type=int, default=36, help='evenly spaced steps of the baseline (d)'
    )
    args = parser.parse_args(argv)

    print(f'Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}')
    print(f'Machine: {machine_line()}')
    print('Case: b218, 2000 rpm, Fx = Fy = 200 N, Fz = 1000 N, defect config/defects/fig14.yaml')
    bearing = load_bearing('b218')
    defect = defect_from_mapping(read_yaml(ROOT / 'config' / 'defects' / 'fig14.yaml'))
    model = BearingModel(bearing, defect)
    model.solve(LOAD, SPEED, 0.0)  # first call: imports, table fits, caches

    # (a) cold single solves
    times, evaluations, converged = [], [], 0
    for angle in np.linspace(0, 2 * np.pi, args.cold, endpoint=False) + 0.01:
        start = time.perf_counter()
        s = model.solve(LOAD, SPEED, angle)
        times.append(time.perf_counter() - start)
        evaluations.append(s.iterations)
        converged += s.converged
    print(
        f'(a) cold single solve + stiffness:  median {1e3 * statistics.median(times):8.3f} ms'
        f'  ({args.cold} cage angles, {converged} converged;'
        f' median {statistics.median(evaluations):.0f} Newton evaluations)'
    )

    # (b) warm-started single solves along a 0.1 deg sequence
    s = model.solve(LOAD, SPEED, 0.0)
    times, evaluations, converged = [], [], 0
    for k in range(1, args.warm + 1):
        start = time.perf_counter()
        s = model.solve(LOAD, SPEED, k * STEP, initial=s)
        times.append(time.perf_counter() - start)
        evaluations.append(s.iterations)
        converged += s.converged
    warm_median = statistics.median(times)
    counts = np.bincount(evaluations)
    histogram = ', '.join(f'{n}: {c}' for n, c in enumerate(counts) if c)
    print(
        f'(b) warm single solve + stiffness:  median {1e3 * warm_median:8.3f} ms'
        f'  (p90 {1e3 * np.percentile(times, 90):.3f} ms, mean {1e3 * np.mean(times):.3f} ms;'
        f' {args.warm} solves 0.1 deg apart, {converged} converged;'
        f' Newton evaluations {{{histogram}}})'
    )

    # (c) the 3600-step sweep
    angles = np.arange(SWEEP_STEPS) * STEP
    times = []
    for _ in range(args.sweeps):
        start = time.perf_counter()
        sweep = model.sweep(LOAD, SPEED, angles)
        times.append(time.perf_counter() - start)
    model_sweep = statistics.median(times)
    print(
        f'(c) sweep, {SWEEP_STEPS} steps + stiffness:  median {model_sweep:8.3f} s'
        f'  (min {min(times):.3f} s of {args.sweeps};'
        f' {1e6 * model_sweep / SWEEP_STEPS:.1f} us per step;'
        f' {np.count_nonzero(sweep.converged)} converged;'
        f' mean {np.mean(sweep.iterations):.2f} Newton evaluations per step)'
    )

    # (d) the nested-root baseline on a subset of steps
    baseline = NestedRootBaseline(model, LOAD, SPEED)
    subset = np.linspace(0, SWEEP_STEPS, args.baseline_steps, endpoint=False).astype(int)
    to_mm = np.array([1e3, 1e3, 1e3, 1.0, 1.0])
    times, worst_diagonal, worst_displacement, failures = [], 0.0, 0.0, 0
    for index in subset:
        # Warm start: the equilibrium one 0.1 deg step earlier (ring and every
        # ball), as the baseline's own previous step in a 0.1 deg sweep would
        # give it; taken from the model's sweep (the same equations, solved
        # to ~1e-12), which saves solving the step before with the baseline.
        before = sweep.step((index - 1) % SWEEP_STEPS)
        u = before.displacement * to_mm
        balls = [state * 1e3 for state in before.ball_state]
        start = time.perf_counter()
        u, diagonal, ok = baseline.solve(index * STEP, u, balls)
        times.append(time.perf_counter() - start)
        failures += not ok
        reference = sweep.step(index)
        k_model = np.diag(reference.stiffness)
        worst_diagonal = max(
            worst_diagonal, np.max(np.abs(diagonal * DIAGONAL_TO_SI - k_model) / np.abs(k_model))
        )
        worst_displacement = max(
            worst_displacement, np.max(np.abs(u[:3] * 1e-3 - reference.displacement[:3]))
        )
    per_step = float(np.mean(times))
    extrapolated = per_step * SWEEP_STEPS
    print(
        f'(d) baseline (nested scipy root, FD stiffness, warm-started):'
        f' {1e3 * per_step:.1f} ms per step'
        f' (mean of {len(subset)} evenly spaced steps,'
        f' median {1e3 * statistics.median(times):.1f} ms);'
        f' extrapolated to {SWEEP_STEPS} steps: {extrapolated:.1f} s'
    )
    print(
        f'    baseline vs model at those steps: diagonal stiffness max relative difference'
        f' {worst_diagonal:.2e}, displacement max difference {worst_displacement:.1e} m,'
        f' {failures} baseline roots not converged'
    )
    # (e) ratios
    print(
        f'(e) speed-up over the baseline: 3600-step sweep {extrapolated / model_sweep:.0f}x;'
        f' one step, baseline vs warm single solve {per_step / warm_median:.0f}x'
    )
    solver_comparison()
    print(
        'Targets: (b) <= 0.5 ms, (c) <= 0.5 s, (e) >= 50x. "Newton evaluations" count Jacobian'
        ' evaluations and residual-only checks alike.'
    )
    return 0


def solver_comparison(runs=SOLVER_RUNS):
    """(f): benchmarks/_solver_workload.py in this tree and in SOLVER_BASELINE's."""
    workload = Path(__file__).resolve().parent / '_solver_workload.py'
    trees = {'now': ROOT, 'before': _baseline.checkout(SOLVER_BASELINE)}
    if trees['before'] is None:
        print(f'(f) baseline commit {SOLVER_BASELINE} not available: no comparison')
        trees.pop('before')
    figures = {label: [] for label in trees}
    for _ in range(runs):
        for label, tree in trees.items():
            _, _, out = _baseline.run_timed(
                [sys.executable, str(workload)], _baseline.environment(tree)
            )
            figures[label].append(json.loads(out))
    print(f'(f) solving, CPU time (median of {runs} runs; {_baseline.load_text()}):')
    keys = (
        ('batch_us_per_step', 'replay-like batches, per step [us]'),
        ('signature_s', '13 signature sweeps [s]'),
        ('sweep_s', 'sweep 0:36:3600 deg (acbb sweep) [s]'),
        ('sweep_turn_s', 'sweep of 3600 x 0.1 deg [s]'),
    )
    for key, text in keys:
        values = {
            label: statistics.median(r[key] for r in rows) for label, rows in figures.items()
        }
        line = '  '.join(f'{label} {value:.4g}' for label, value in values.items())
        ratio = f'  ({values["before"] / values["now"]:.2f}x)' if 'before' in values else ''
        print(f'    {text:38s} {line}{ratio}')
    now = figures['now'][-1]
    print(
        f'    Newton evaluations per step: batches {now["batch_evaluations"]:.2f},'
        f' sweep {now["sweep_evaluations"]:.2f}'
        + (
            f' (before: {figures["before"][-1]["batch_evaluations"]:.2f},'
            f' {figures["before"][-1]["sweep_evaluations"]:.2f})'
            if 'before' in figures
            else ''
        )
        + '; all converged: '
        + str(all(now[k] for k in ('batch_converged', 'signature_converged', 'sweep_converged')))
    )
    if 'before' in figures:
        before = figures['before'][-1]
        worst = {}
        for key in (
            'batch_displacement',
            'batch_stiffness_zz',
            'signature_stiffness',
            'sweep_stiffness_zz',
            'sweep_force_inner',
        ):
            a, b = np.asarray(now[key]), np.asarray(before[key])
            worst[key] = float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
        print(
            '    largest difference now - before, relative to the largest value: '
            + ', '.join(f'{key} {value:.1e}' for key, value in worst.items())
        )


if __name__ == '__main__':
    sys.exit(main())
