"""Results in plain data: the JSON and CSV forms of solutions and sweeps (SI units)."""

import csv
import json

import numpy as np
import orjson

from acbb_ros.model.solver import DOF_NAMES


def solution_to_dict(solution):
    """Return the ``acbb solve --json`` object (SI: m, rad, N, N/m, N m/rad, Hz)."""
    balls = [
        {
            'azimuth': float(solution.azimuth[j]),
            'contact_angle_inner': float(solution.contact_angle_inner[j]),
            'contact_angle_outer': float(solution.contact_angle_outer[j]),
            'force_inner': float(solution.force_inner[j]),
            'force_outer': float(solution.force_outer[j]),
            'defect_drop': float(solution.defect_drop[j]),
        }
        for j in range(len(solution.azimuth))
    ]
    return {
        'converged': bool(solution.converged),
        'status': solution.status.value,
        'status_message': solution.status_message,
        'free_dofs': list(solution.free_dofs),
        'iterations': int(solution.iterations),
        'residual_norm': _finite_or_none(solution.residual_norm),
        'displacement': dict(zip(DOF_NAMES, map(float, solution.displacement), strict=True)),
        'stiffness': [[_finite_or_none(v) for v in row] for row in solution.stiffness],
        'balls': balls,
        'frequencies': solution.frequencies.as_dict(),
        'loaded_contact_angle': float(solution.loaded_contact_angle),
        'cage_angle': float(solution.cage_angle),
        'speed': solution.speed,
        'load': solution.load.as_dict(),
        'options': solution.options.as_dict(),
    }


def sweep_to_dict(sweep):
    return {
        'cage_angle': [float(a) for a in sweep.cage_angle],
        'time': [_finite_or_none(t) for t in sweep.time],
        'steps': [solution_to_dict(sweep.step(i)) for i in range(len(sweep))],
    }


def _finite_or_none(value):
    value = float(value)
    return value if np.isfinite(value) else None  # JSON has no NaN


def write_sweep_csv(sweep, path):
    """One row per step: state, diagonal stiffness, then per-ball columns (ball numbers from 1)."""
    n = sweep.azimuth.shape[1]
    per_ball = (
        'azimuth',
        'contact_angle_inner',
        'contact_angle_outer',
        'force_inner',
        'force_outer',
        'defect_drop',
    )
    header = (
        ['cage_angle', 'time', 'converged', 'iterations', 'residual_norm']
        + [f'displacement_{d}' for d in DOF_NAMES]
        + [f'stiffness_{d}{d}' for d in DOF_NAMES]
        + [f'ball{j + 1}_{name}' for j in range(n) for name in per_ball]
    )
    diagonal = np.diagonal(sweep.stiffness, axis1=1, axis2=2)
    stacked = np.stack([getattr(sweep, name) for name in per_ball], -1).reshape(len(sweep), -1)
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for i in range(len(sweep)):
            writer.writerow(
                [
                    repr(float(sweep.cage_angle[i])),
                    repr(float(sweep.time[i])),
                    int(sweep.converged[i]),
                    int(sweep.iterations[i]),
                    repr(float(sweep.residual_norm[i])),
                ]
                + [repr(float(v)) for v in sweep.displacement[i]]
                + [repr(float(v)) for v in diagonal[i]]
                + [repr(float(v)) for v in stacked[i]]
            )


# --------------------------------------------------------------------------
# Large sweeps: the same JSON text, built column by column, and a columnar .npz

#: ``sweep_json`` fields of each ball, in ``solution_to_dict`` order.
_BALL_FIELDS = (
    'azimuth',
    'contact_angle_inner',
    'contact_angle_outer',
    'force_inner',
    'force_outer',
    'defect_drop',
)


def _float_block_texts(block, finite_only):
    """Texts of a (steps, k) float block, row after row, in one flat list.

    One orjson call and one split for the whole block (per column, the object
    arrays and their concatenation took as long as the formatting). orjson
    writes a non-finite value as ``null``: kept where the dict form has
    ``null`` (columns where ``finite_only`` is True), else ``NaN`` /
    ``Infinity`` / ``-Infinity`` as ``json`` writes them.
    """
    flat = np.ascontiguousarray(block, dtype=float).ravel()
    if flat.size == 0:
        return []
    texts = orjson.dumps(flat, option=orjson.OPT_SERIALIZE_NUMPY)[1:-1].decode().split(',')
    bad = ~np.isfinite(flat) & ~np.broadcast_to(finite_only, block.shape).ravel()
    for k in np.flatnonzero(bad).tolist():
        texts[k] = json.dumps(float(flat[k]))
    return texts


def sweep_json(sweep):
    """
    Return the JSON text of :func:`sweep_to_dict`, built faster.

    A 3600-step sweep of a 25-ball bearing is ~16 MB of JSON; building the
    3600 dicts and encoding them with ``json`` took ~0.8 s. This formats the
    floats of every step at once (:func:`_float_block_texts`: they lie side
    by side in one (steps, k) block, in the order the dict form has them) and
    fills one template per step. The layout (keys, order, ``", "`` and ``": "``
    separators) is ``json.dumps``'s; a float's text is shortest round-trip, so
    the text parses to the dict form's values exactly (``test_sweep_output``).
    """
    steps = len(sweep)
    # Status, its words, the free DOFs and the load repeat from step to step: each text made once.
    status_texts = {}
    free_texts = {}
    load_texts = {}
    free_rows = np.asarray(sweep.free_dofs, dtype=bool).reshape(steps, len(DOF_NAMES))
    heads, load_column = [], []
    for i, (converged, iterations) in enumerate(
        zip(sweep.converged.tolist(), sweep.iterations.tolist(), strict=True)
    ):
        key = (sweep.status[i], sweep.status_message[i])
        status_text = status_texts.get(key)
        if status_text is None:
            status_text = status_texts[key] = (json.dumps(key[0].value), json.dumps(key[1]))
        free = tuple(free_rows[i].tolist())
        free_text = free_texts.get(free)
        if free_text is None:
            names = [name for name, flag in zip(DOF_NAMES, free, strict=True) if flag]
            free_text = free_texts[free] = json.dumps(names)
        heads.append(
            ('true' if converged else 'false', *status_text, free_text, str(int(iterations)))
        )
        load = sweep.loads[i]
        load_text = load_texts.get(load)
        if load_text is None:
            load_text = load_texts[load] = json.dumps(load.as_dict())
        load_column.append(load_text)
    n_balls = np.asarray(sweep.azimuth).shape[1]
    dofs = len(DOF_NAMES)
    # The floats of a step in template order: residual norm, displacement, stiffness, the
    # balls' fields ball by ball, frequencies, loaded contact angle, cage angle, speed.
    parts = [
        (np.reshape(sweep.residual_norm, (steps, 1)), True),
        (np.reshape(sweep.displacement, (steps, -1)), False),
        (np.reshape(sweep.stiffness, (steps, -1)), True),
        (
            np.stack([np.asarray(getattr(sweep, name)) for name in _BALL_FIELDS], axis=-1).reshape(
                steps, -1
            ),
            False,
        ),
        (np.reshape(sweep.frequencies, (steps, -1)), False),
        (np.reshape(sweep.loaded_contact_angle, (steps, 1)), False),
        (np.reshape(sweep.cage_angle, (steps, 1)), False),
        (np.reshape(sweep.speeds, (steps, 1)), False),
    ]
    block = np.concatenate([np.asarray(values, dtype=float) for values, _ in parts], axis=1)
    finite_only = np.concatenate([np.full(values.shape[1], flag) for values, flag in parts])
    texts = _float_block_texts(block, finite_only)
    width = block.shape[1]
    cage_column = width - 2  # the cage angle's texts, also the top-level list
    displacement = ', '.join(f'"{name}": %s' for name in DOF_NAMES)
    stiffness = ', '.join(['[' + ', '.join(['%s'] * dofs) + ']'] * dofs)
    ball = '{' + ', '.join(f'"{name}": %s' for name in _BALL_FIELDS) + '}'
    frequencies = ', '.join(f'"{name}": %s' for name in ('ftf', 'bpfo', 'bpfi', 'bsf'))
    options = json.dumps(sweep.options.as_dict()).replace('%', '%%')
    template = (
        '{"converged": %s, "status": %s, "status_message": %s, "free_dofs": %s, '
        '"iterations": %s, "residual_norm": %s, '
        f'"displacement": {{{displacement}}}, "stiffness": [{stiffness}], '
        f'"balls": [{", ".join([ball] * n_balls)}], "frequencies": {{{frequencies}}}, '
        '"loaded_contact_angle": %s, "cage_angle": %s, "speed": %s, "load": %s, '
        f'"options": {options}}}'
    )
    time_texts = _float_block_texts(np.reshape(sweep.time, (steps, 1)), np.array([True]))
    rows = [
        template % (*heads[i], *texts[i * width : (i + 1) * width], load_column[i])
        for i in range(steps)
    ]
    return (
        '{"cage_angle": ['
        + ', '.join(texts[cage_column::width])
        + '], "time": ['
        + ', '.join(time_texts)
        + '], "steps": ['
        + ', '.join(rows)
        + ']}'
    )


#: Arrays of a :class:`~acbb_ros.model.solver.Sweep` written by :func:`write_sweep_npz`.
NPZ_ARRAYS = (
    'cage_angle',
    'time',
    'converged',
    'iterations',
    'residual_norm',
    'displacement',
    'stiffness',
    'azimuth',
    'contact_angle_inner',
    'contact_angle_outer',
    'force_inner',
    'force_outer',
    'defect_drop',
    'loaded_contact_angle',
    'frequencies',
    'speeds',
)


def write_sweep_npz(sweep, path):
    """
    Write a sweep column by column to a NumPy ``.npz`` file (SI units, uncompressed).

    One array per :data:`NPZ_ARRAYS` name with the :class:`Sweep` shapes
    (leading axis = step), plus ``loads`` (T, 5: fx, fy, fz [N], mx, my
    [N m]), ``status`` and ``status_message`` (T,: texts), ``free_dofs`` (T, 5:
    bool, in ``dof_names`` order), ``dof_names``, ``frequency_names`` and
    ``options`` (the modelling options as a JSON text). ``numpy.load(path)``
    reads it back; for a 3600-step sweep it is ~4 MB, against ~16 MB of JSON.
    """
    arrays = {name: np.asarray(getattr(sweep, name)) for name in NPZ_ARRAYS}
    arrays['loads'] = np.array(
        [[load.fx, load.fy, load.fz, load.mx, load.my] for load in sweep.loads], dtype=float
    ).reshape(len(sweep), 5)
    arrays['dof_names'] = np.array(DOF_NAMES)
    arrays['frequency_names'] = np.array(('ftf', 'bpfo', 'bpfi', 'bsf'))
    arrays['options'] = np.array(json.dumps(sweep.options.as_dict()))
    arrays['status'] = np.array([status.value for status in sweep.status])
    arrays['status_message'] = np.array(sweep.status_message)
    arrays['free_dofs'] = np.asarray(sweep.free_dofs, dtype=bool).reshape(len(sweep), 5)
    with open(path, 'wb') as handle:
        np.savez(handle, **arrays)
