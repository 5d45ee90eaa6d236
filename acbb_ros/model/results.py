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


def _json_numbers(values, finite_only=False):
    """JSON texts of the floats in ``values`` (any shape), shortest round-trip.

    orjson formats the floats (ryu: the shortest text that reads back to the
    same double, as ``float.__repr__``, ~6x faster; the text may differ from
    ``json.dumps``'s, e.g. ``1e-7`` for ``1e-07``, ``0.00001`` for
    ``1e-05``, the same value). Non-finite values are ``NaN`` /
    ``Infinity`` / ``-Infinity`` as ``json`` writes them, or ``null`` where the
    dict form uses :func:`_finite_or_none` (``finite_only``).
    """
    values = np.asarray(values, dtype=float)
    flat = np.ascontiguousarray(values.ravel())
    if flat.size == 0:
        return np.empty(values.shape, dtype=object)
    text = orjson.dumps(flat, option=orjson.OPT_SERIALIZE_NUMPY).decode()
    texts = np.array(text[1:-1].split(','), dtype=object)
    bad = ~np.isfinite(flat)
    if bad.any():
        if finite_only:
            texts[bad] = 'null'
        else:
            texts[bad] = [json.dumps(v) for v in flat[bad].tolist()]
    return texts.reshape(values.shape)


def _texts(step_texts):
    """One text per step, as a (steps, 1) object column."""
    return np.array(step_texts, dtype=object).reshape(-1, 1)


def sweep_json(sweep):
    """
    Return the JSON text of :func:`sweep_to_dict`, built faster.

    A 3600-step sweep of a 25-ball bearing is ~16 MB of JSON; building the
    3600 dicts and encoding them with ``json`` took ~0.8 s. This formats each
    column of the sweep once (:func:`_json_numbers`), lays the texts of each
    step side by side in one row and fills one template per step. The layout
    (keys, order, ``", "`` and ``": "`` separators) is ``json.dumps``'s; a
    float's text is shortest round-trip, so the text parses to the dict form's
    values exactly (``test_sweep_output``).
    """
    steps = len(sweep)
    columns = [
        _texts(['true' if c else 'false' for c in sweep.converged.tolist()]),
    ]
    # Status, its words and the free DOFs repeat from step to step: each text made once.
    status_texts = {}
    free_texts = {}
    load_texts = {}
    free_rows = np.asarray(sweep.free_dofs, dtype=bool).reshape(steps, len(DOF_NAMES))
    status_column, free_column, load_column = [], [], []
    for i in range(steps):
        key = (sweep.status[i], sweep.status_message[i])
        status_text = status_texts.get(key)
        if status_text is None:
            status_text = status_texts[key] = (json.dumps(key[0].value), json.dumps(key[1]))
        status_column.append(status_text)
        free = tuple(free_rows[i].tolist())
        free_text = free_texts.get(free)
        if free_text is None:
            names = [name for name, flag in zip(DOF_NAMES, free, strict=True) if flag]
            free_text = free_texts[free] = json.dumps(names)
        free_column.append(free_text)
        load = sweep.loads[i]
        load_text = load_texts.get(load)
        if load_text is None:
            load_text = load_texts[load] = json.dumps(load.as_dict())
        load_column.append(load_text)
    n_balls = np.asarray(sweep.azimuth).shape[1]
    cage = _json_numbers(sweep.cage_angle)
    columns += [
        np.array(status_column, dtype=object).reshape(steps, 2),
        _texts(free_column),
        _texts([str(int(i)) for i in sweep.iterations.tolist()]),
        _json_numbers(sweep.residual_norm, finite_only=True).reshape(steps, 1),
        _json_numbers(sweep.displacement).reshape(steps, -1),
        _json_numbers(sweep.stiffness, finite_only=True).reshape(steps, -1),
        np.stack([_json_numbers(getattr(sweep, name)) for name in _BALL_FIELDS], axis=-1).reshape(
            steps, -1
        ),
        _json_numbers(sweep.frequencies).reshape(steps, -1),
        _json_numbers(sweep.loaded_contact_angle).reshape(steps, 1),
        cage.reshape(steps, 1),
        _json_numbers(sweep.speeds).reshape(steps, 1),
        _texts(load_column),
    ]
    rows = np.concatenate(columns, axis=1).tolist() if steps else []
    dofs = len(DOF_NAMES)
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
    time = _json_numbers(sweep.time, finite_only=True)
    return (
        '{"cage_angle": ['
        + ', '.join(cage.tolist())
        + '], "time": ['
        + ', '.join(time.tolist())
        + '], "steps": ['
        + ', '.join([template % tuple(row) for row in rows])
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
