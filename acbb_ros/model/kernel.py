"""The compiled Newton kernel: ``_newton_kernel.c`` through ctypes (docs/model.md §9.8).

The solver's Newton iteration (:meth:`BearingModel._newton
<acbb_ros.model.solver.BearingModel._newton>`) spends its time in a few
dozen numpy operations per iteration on arrays of B x N balls: at the batch
sizes of a replay (~80 steps x 16 balls) numpy is bound both by the number
of its calls and by the work per element. ``acbb_newton`` in
``_newton_kernel.c`` runs the whole iteration of a batch in one call, every
element to its end on its own (the elements are independent: the numpy
loop's active set only skips the finished ones): per evaluation the
linearisation of every ball (:meth:`BallEquations.linearise
<acbb_ros.model.ball_equations.BallEquations.linearise>`), both
condensations, the ridge-regularised 5x5 ring solve, the steps, the
convergence sizes, the residual-only check of the last step
(``BearingModel._verify_step``) and the damped update. The set-up, the
statuses, an element out of iterations, the retries and the results stay in
Python (``BearingModel._newton_compiled``). Measured on a replay's batches
the numpy bookkeeping of the active set cost as much as the kernel's
arithmetic, hence the one call per solve rather than per iteration.
``acbb_phase_start`` does ``BearingModel._phase_start`` (the reference start)
from the same ``_PhaseTable``, and ``acbb_invert_ring`` the table's compliance.

It is plain C99 without the Python C API, built by ``setup.py`` as a
setuptools extension (so ``pip install .`` compiles it; gcc or any C99
compiler) and loaded here with ctypes from the file next to this module
named ``_newton_kernel`` + one of :data:`importlib.machinery.EXTENSION_SUFFIXES`.
It is not an importable Python module.

The numpy code stays the reference and the fallback, complete on its own:

``BearingModel(..., kernel=...)``
    ``'auto'`` (default): the compiled kernel if the library loads, else
    numpy, with one :class:`RuntimeWarning` per process that names why.
    ``'compiled'``: the kernel, or :class:`KernelUnavailable` naming why.
    ``'numpy'``: the numpy code.

The environment variable :data:`ENVIRONMENT_VARIABLE` (``ACBB_KERNEL``), if
set, replaces ``'auto'`` with its value (``auto``, ``compiled`` or
``numpy``), e.g. ``ACBB_KERNEL=numpy acbb replay ...`` to compare the two in
a process that builds its models itself. The two agree to rounding in every
stage (test/test_newton_kernel.py) and to the solver's tolerance in every
solution.
"""

import functools
import hashlib
import importlib.machinery
import os
import warnings
from pathlib import Path

import numpy as np

#: The kernel choices of ``BearingModel(kernel=...)``.
KERNELS = ('auto', 'compiled', 'numpy')
#: If set, its value replaces ``'auto'`` (one of :data:`KERNELS`).
ENVIRONMENT_VARIABLE = 'ACBB_KERNEL'
#: The library's file name without its suffix (next to this module).
LIBRARY_NAME = '_newton_kernel'
#: The C source (shipped in the sdist; in a source checkout next to the library).
SOURCE_NAME = '_newton_kernel.c'
#: The calling convention this module speaks (acbb_kernel_version() of the C file).
KERNEL_VERSION = 3
#: The largest table degree the C struct holds (ACBB_MAX_DEGREE + 1 coefficients).
_MAX_COEFFICIENTS = 16
#: Phase tables whose checked arrays and addresses a kernel keeps (the last used): the
#: solver keeps PHASE_TABLES_KEPT = 2 and starts each batch from the nearer, so the replay's
#: batches alternate between two (one kept, a third of them checked again).
TABLES_CACHED = 2


class KernelUnavailable(RuntimeError):
    """``kernel='compiled'`` was asked for but the library cannot be used; says why."""


def _model_struct():
    """Return the ctypes mirror of ``acbb_model`` in _newton_kernel.c (built on first use)."""
    import ctypes

    class Model(ctypes.Structure):
        _fields_ = [
            ('inner_free', ctypes.c_double),
            ('outer_free', ctypes.c_double),
            ('diameter_ratio', ctypes.c_double),
            ('centrifugal', ctypes.c_double),
            ('gyro', ctypes.c_double),
            ('centre_distance', ctypes.c_double),
            ('open_stiffness', ctypes.c_double),
            ('force_tolerance', ctypes.c_double),
            ('relative_force_tolerance', ctypes.c_double),
            ('inverse_length_tolerance', ctypes.c_double),
            ('ring_tolerance_scale', ctypes.c_double * 5),
            ('ridge', ctypes.c_double),
            ('degree', ctypes.c_int64),
            ('verify', ctypes.c_int64),
            ('value', (ctypes.c_double * _MAX_COEFFICIENTS) * 2),
            ('slope', (ctypes.c_double * _MAX_COEFFICIENTS) * 2),
        ]

    return Model


def _library_folder():
    """Where the library is looked for: beside this module."""
    return Path(__file__).parent


def library_path(folder=None):
    """Return the library in ``folder`` (default: beside this module), or None.

    The first file ``_newton_kernel`` + one of EXTENSION_SUFFIXES there.
    """
    folder = _library_folder() if folder is None else Path(folder)
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = folder / (LIBRARY_NAME + suffix)
        if candidate.is_file():
            return candidate
    return None


def source_digest(path):
    """SHA-256 (hex) of a C source file, as setup.py embeds it in the library it builds."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@functools.lru_cache(maxsize=None)
def load_library():
    """Return ``(library, None)`` or ``(None, reason)``: the loaded kernel, checked, once.

    Checked: the file exists, loads, speaks :data:`KERNEL_VERSION`, its
    struct has the size of this module's mirror, and, where the C source is
    next to it (a source checkout), it was built from that source (else it
    is stale: rebuild with ``tools/setup-env``).
    """
    path = library_path()
    if path is None:
        suffixes = ', '.join(importlib.machinery.EXTENSION_SUFFIXES)
        return None, (
            f'no {LIBRARY_NAME}{{{suffixes}}} in {_library_folder()} '
            '(not built: install with `pip install .` or run tools/setup-env)'
        )
    import ctypes

    try:
        library = ctypes.CDLL(str(path))
    except OSError as error:
        return None, f'{path} does not load: {error}'
    try:
        version = library.acbb_kernel_version
        size = library.acbb_model_size
        digest = library.acbb_kernel_source
    except AttributeError as error:
        return None, f'{path} is not the Newton kernel: {error}'
    version.restype = ctypes.c_int
    size.restype = ctypes.c_size_t
    digest.restype = ctypes.c_char_p
    if version() != KERNEL_VERSION:
        return None, f'{path} has kernel version {version()}, this module needs {KERNEL_VERSION}'
    if size() != ctypes.sizeof(_model_struct()):
        return None, f'{path} was built with another model layout (rebuild it)'
    source = path.parent / SOURCE_NAME
    if source.is_file() and digest().decode() != source_digest(source):
        return None, f'{path} was built from another {SOURCE_NAME} (stale: rebuild it)'
    _declare(library)
    return library, None


def _declare(library):
    """Set the argument and result types of the library's functions (and _address's helpers)."""
    global _ADDRESS_OF, _BYTE_AT
    import ctypes

    _ADDRESS_OF, _BYTE_AT = ctypes.addressof, ctypes.c_char.from_buffer

    pointer, integer, real = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
    signatures = {
        'acbb_linearise': [pointer, integer] + [pointer] * 12,
        'acbb_residual': [pointer, integer] + [pointer] * 8,
        'acbb_condense_balls': [integer, integer] + [pointer] * 10,
        'acbb_condense_ring': [integer, integer] + [pointer] * 7,
        'acbb_solve_ring': [integer, real, pointer, pointer, pointer],
        'acbb_invert_ring': [integer, pointer, pointer],
        'acbb_phase_start': [integer]
        + [pointer] * 7
        + [integer, integer, real]
        + [pointer, pointer, integer, integer, integer, real, pointer, pointer, pointer, real]
        + [pointer, pointer, real, real, pointer, pointer],
        'acbb_newton': [pointer, integer, integer]
        + [pointer] * 5
        + [integer, pointer, integer, pointer, integer, integer, pointer, real, pointer, integer]
        + [pointer] * 9,
    }
    for name, arguments in signatures.items():
        function = getattr(library, name)
        function.argtypes = arguments
        function.restype = ctypes.c_int if name in ('acbb_newton', 'acbb_phase_start') else None


@functools.lru_cache(maxsize=None)
def _warn_fallback(reason):
    """Say once per process (and reason) that 'auto' fell back to the numpy kernel."""
    warnings.warn(
        f'acbb_ros: the compiled Newton kernel is not available, solving with numpy '
        f'(the same results, slower): {reason}',
        RuntimeWarning,
        stacklevel=4,
    )


def resolve(kernel):
    """Return ``'compiled'`` or ``'numpy'`` for a :data:`KERNELS` choice (see module doc).

    Raises
    ------
    ValueError
        ``kernel`` (or :data:`ENVIRONMENT_VARIABLE` for ``'auto'``) is not a choice.
    KernelUnavailable
        ``'compiled'`` was asked for and the library cannot be used.
    """
    if kernel not in KERNELS:
        raise ValueError(f'kernel must be one of {", ".join(KERNELS)}, got {kernel!r}')
    if kernel == 'auto':
        kernel = os.environ.get(ENVIRONMENT_VARIABLE, 'auto').strip() or 'auto'
        if kernel not in KERNELS:
            raise ValueError(
                f'{ENVIRONMENT_VARIABLE} must be one of {", ".join(KERNELS)}, got {kernel!r}'
            )
    if kernel == 'numpy':
        return 'numpy'
    library, reason = load_library()
    if library is not None:
        return 'compiled'
    if kernel == 'compiled':
        raise KernelUnavailable(f'the compiled Newton kernel cannot be used: {reason}')
    _warn_fallback(reason)
    return 'numpy'


#: ctypes.addressof and ctypes.c_char.from_buffer, set when the library loads (ctypes is
#: imported only then): see _address.
_ADDRESS_OF = _BYTE_AT = None


def _address(array):
    """Return the address of a C-contiguous array's data, as the kernel's pointers take it.

    By the buffer protocol (~0.35 us) rather than ``array.ctypes.data`` (~1 us, a
    new ctypes helper object per call): a batch passes some 40 arrays.
    Read-only and empty arrays, which export no writable byte, take the
    general way.
    """
    try:
        return _ADDRESS_OF(_BYTE_AT(array))
    except (TypeError, ValueError, BufferError):
        return array.ctypes.data


def _c_array(values, dtype=float):
    return np.ascontiguousarray(values, dtype=dtype)


class NewtonKernel:
    """The compiled kernel bound to one model's ball equations and solver constants.

    Parameters
    ----------
    balls : BallEquations
        The ball equations (free lengths, Hertz tables, kinematic coefficients).
    centre_distance : float
        A0 [m]: at zero speed a ball with |A| < A0 has room (``_centre_free_balls``).
    constants : dict
        The solver's constants by the C struct's names: ``open_stiffness``,
        ``force_tolerance``, ``relative_force_tolerance``,
        ``inverse_length_tolerance``, ``ring_tolerance_scale`` (5,), ``ridge``
        and ``verify``.
    """

    def __init__(self, balls, centre_distance, constants):
        self._parameters = (balls, centre_distance, dict(constants))
        library, reason = load_library()
        if library is None:
            raise KernelUnavailable(f'the compiled Newton kernel cannot be used: {reason}')
        self._library = library
        model = _model_struct()()
        model.inner_free, model.outer_free = (float(value) for value in balls.free)
        model.diameter_ratio = balls.diameter_ratio
        model.centrifugal = balls.centrifugal_coefficient
        model.gyro = balls.gyro_coefficient
        model.centre_distance = centre_distance
        for name in (
            'open_stiffness',
            'force_tolerance',
            'relative_force_tolerance',
            'inverse_length_tolerance',
            'ridge',
        ):
            setattr(model, name, float(constants[name]))
        model.ring_tolerance_scale[:] = [float(v) for v in constants['ring_tolerance_scale']]
        model.verify = int(bool(constants['verify']))
        coefficients = balls.tables.coefficients  # (contact, value/slope, power), lowest first
        degree = coefficients.shape[2] - 1
        if degree + 1 > _MAX_COEFFICIENTS:
            raise KernelUnavailable(f'Hertz tables of degree {degree} exceed the kernel\'s')
        model.degree = degree
        for contact in range(2):
            model.value[contact][: degree + 1] = coefficients[contact, 0].tolist()
            model.slope[contact][: degree + 1] = coefficients[contact, 1].tolist()
        self._model = model
        self._table_cache = ()  # ((table, balls, arguments), ...), newest first: _table_arguments
        import ctypes

        self._model_address = ctypes.addressof(model)

    def __reduce__(self):
        """Pickle by the parameters (the library and its struct are rebuilt on loading)."""
        return (NewtonKernel, self._parameters)

    # --- the stages, on arrays of any batch shape (for the tests) ------------------------
    def linearise(self, x, a, omega_sq):
        """Return :class:`BallLinearisation` at X, A (2, ...), omega^2 broadcasting."""
        from acbb_ros.model.ball_equations import BallLinearisation

        x, a = _c_array(x), _c_array(a)
        shape = x.shape[1:]
        count = int(np.prod(shape))
        omega = _c_array(np.broadcast_to(omega_sq, shape))
        vectors = [np.empty((2,) + shape) for _ in range(2)]
        blocks = [np.empty((2, 2) + shape) for _ in range(4)]
        deflection, normal, load = (
            np.empty((2,) + shape),
            np.empty((2, 2) + shape),
            np.empty((2,) + shape),
        )
        outputs = vectors + blocks + [deflection, normal, load]
        self._library.acbb_linearise(
            self._model_address,
            count,
            _address(x),
            _address(a),
            _address(omega),
            *(_address(array) for array in outputs),
        )
        return BallLinearisation(*outputs)

    def residual(self, x, a, omega_sq):
        """Return what :meth:`BallEquations.residual` does: E, r, deflections, loads, normals."""
        x, a = _c_array(x), _c_array(a)
        shape = x.shape[1:]
        omega = _c_array(np.broadcast_to(omega_sq, shape))
        residual, reaction, deflection, load = (np.empty((2,) + shape) for _ in range(4))
        normal = np.empty((2, 2) + shape)
        self._library.acbb_residual(
            self._model_address,
            int(np.prod(shape)),
            _address(x),
            _address(a),
            _address(omega),
            *(_address(v) for v in (residual, reaction, deflection, load, normal)),
        )
        return residual, reaction, deflection, load, normal

    def condense_balls(self, lin, resting=False):
        """Return what ``solver._condense_balls`` does: w_g, M_a, S and r*."""
        inputs = [
            _c_array(v)
            for v in (
                lin.residual,
                lin.reaction,
                lin.residual_x,
                lin.residual_a,
                lin.reaction_x,
                lin.reaction_a,
            )
        ]
        shape = inputs[0].shape[1:]
        w_g, reduced = np.empty((2,) + shape), np.empty((2,) + shape)
        m_a, stiffness = np.empty((2, 2) + shape), np.empty((2, 2) + shape)
        self._library.acbb_condense_balls(
            int(np.prod(shape)),
            int(bool(resting)),
            *(_address(v) for v in inputs),
            *(_address(v) for v in (w_g, m_a, stiffness, reduced)),
        )
        return w_g, m_a, stiffness, reduced

    def condense_ring(self, maps, ball_stiffness, reaction, reduced):
        """``solver._condense`` and ``solver._to_ring_pair``: k (B, 5, 5), total, rhs (B, 5)."""
        maps = _c_array(maps)
        inputs = [_c_array(v) for v in (ball_stiffness, reaction, reduced)]
        batch, _, _, balls = maps.shape
        k, total, rhs = np.empty((batch, 5, 5)), np.empty((batch, 5)), np.empty((batch, 5))
        self._library.acbb_condense_ring(
            batch,
            balls,
            _address(maps),
            *(_address(v) for v in inputs),
            _address(k),
            _address(total),
            _address(rhs),
        )
        return k, total, rhs

    def solve_ring(self, k, rhs, ridge):
        """Solve (k + ridge max|diag k| I) du = rhs: the ring step (NaN where singular)."""
        k, rhs = _c_array(k), _c_array(rhs)
        du = np.empty(rhs.shape)
        self._library.acbb_solve_ring(
            len(k), float(ridge), _address(k), _address(rhs), _address(du)
        )
        return du

    def invert(self, matrices):
        """Return the inverse of each 5x5 matrix (M, 5, 5); zeros for one that is singular.

        What ``_build_phase_table`` makes of the reference's stiffness in numpy
        (np.linalg.inv, or per matrix LAPACK's dgesv where one is singular):
        LU with partial pivoting, a singular matrix one with an exactly zero
        pivot.
        """
        matrices = _c_array(matrices)
        _check('matrices', matrices, (len(matrices), 5, 5), np.float64)
        inverse = np.empty(matrices.shape)
        self._library.acbb_invert_ring(len(matrices), _address(matrices), _address(inverse))
        return inverse

    # --- the Newton iteration ------------------------------------------------------------
    def newton(
        self,
        x,
        u,
        offsets,
        maps,
        load,
        omega_sq,
        still,
        resting,
        fixed_ring,
        pinned,
        caps,
        max_iterations,
        results,
    ):
        """Run ``acbb_newton``: every element of a batch iterated to its end (see the C file).

        x (2, B, N) and u (B, 5) are the start and receive each element's
        final state; ``load`` is (5,) or (B, 5), ``omega_sq`` (1,) or (B,);
        ``still`` and ``pinned`` (B,) uint8 or None; ``caps`` the StepCaps.
        ``results`` names the outputs, C-contiguous: codes (B,) int8,
        evaluations (B,) int64, stiffness (B, 5, 5), residual_norm (B,),
        reaction (B, 5), contact_angle, contact_load and deflection (2, B, N),
        and sensitivity (B, N, 2, 2) or None.
        """
        batch, balls = u.shape[0], x.shape[2]
        for name, array, shape in (
            ('x', x, (2, batch, balls)),
            ('u', u, (batch, 5)),
            ('offsets', offsets, (2, batch, balls)),
            ('maps', maps, (batch, 5, 2, balls)),
            ('load', load, (batch, 5) if load.ndim == 2 else (5,)),
            ('omega_sq', omega_sq, (batch,) if len(omega_sq) != 1 else (1,)),
        ):
            _check(name, array, shape, np.float64)
        for name, flags in (('still', still), ('pinned', pinned)):
            if flags is not None:
                _check(name, flags, (batch,), np.uint8)
        outputs = []
        for name, shape, dtype in (
            ('codes', (batch,), np.int8),
            ('evaluations', (batch,), np.int64),
            ('stiffness', (batch, 5, 5), np.float64),
            ('residual_norm', (batch,), np.float64),
            ('reaction', (batch, 5), np.float64),
            ('contact_angle', (2, batch, balls), np.float64),
            ('contact_load', (2, batch, balls), np.float64),
            ('deflection', (2, batch, balls), np.float64),
            ('sensitivity', (batch, balls, 2, 2), np.float64),
        ):
            array = results[name]
            if array is None and name == 'sensitivity':
                outputs.append(None)
                continue
            _check(name, array, shape, dtype)
            outputs.append(_address(array))
        ring_cap_scale = _c_array(caps.ring_scale)
        failed = self._library.acbb_newton(
            self._model_address,
            batch,
            balls,
            _address(x),
            _address(u),
            _address(offsets),
            _address(maps),
            _address(load),
            5 if load.ndim == 2 else 0,
            _address(omega_sq),
            0 if len(omega_sq) == 1 else 1,
            None if still is None else _address(still),
            int(bool(resting)),
            int(bool(fixed_ring)),
            None if pinned is None else _address(pinned),
            1 / caps.ball,
            _address(ring_cap_scale),
            int(max_iterations),
            *outputs,
        )
        if failed:
            raise MemoryError('acbb_newton: out of memory')

    def phase_start(self, table, cage_angles, loads, anchor, geometry, scale_limit, free):
        """Run ``acbb_phase_start``: ``BearingModel._phase_start`` from its table.

        ``table`` a ``_PhaseTable``; cage angles (T,), loads (T, 5) or (5,);
        ``anchor`` a converged Solution or None; ``geometry`` the steps'
        ``_Geometry``; ``free`` the free lengths (r_i - D/2, r_o - D/2).
        Returns the starting ring (T, 5) and balls (T, N, 4).
        """
        cage_angles = _c_array(cage_angles)
        loads = _c_array(loads)
        steps, balls = geometry.azimuth.shape
        # (`kept` holds the arrays whose addresses these are for the call, whatever another
        # thread's solve does to the cache meanwhile.)
        rows, table_load, table_addresses, kept = self._table_arguments(table, balls)
        offsets, maps = _c_array(geometry.offsets(1.0)), _c_array(geometry.maps)
        _check('cage_angles', cage_angles, (steps,), np.float64)
        _check('loads', loads, (steps, 5) if loads.ndim == 2 else (5,), np.float64)
        correct = bool((loads != table_load).any())  # some load differs from the table's
        if anchor is None:
            anchor_values = [np.zeros(5), np.zeros(5), np.zeros((balls, 4))]
            anchor_cage = 0.0
        else:
            anchor_values = [
                _c_array(anchor.load.vector),
                _c_array(anchor.displacement),
                _c_array(anchor.ball_state),
            ]
            anchor_cage = float(anchor.cage_angle)
            correct = correct or bool((anchor_values[0] != table_load).any())
        ring, start = np.empty((steps, 5)), np.empty((steps, balls, 4))
        failed = self._library.acbb_phase_start(
            rows,
            *table_addresses,
            steps,
            balls,
            2 * np.pi / balls,
            _address(cage_angles),
            _address(loads),
            5 if loads.ndim == 2 else 0,
            int(correct),
            int(anchor is not None),
            anchor_cage,
            *(_address(a) for a in anchor_values),
            float(scale_limit),
            _address(offsets),
            _address(maps),
            float(free[0]),
            float(free[1]),
            _address(ring),
            _address(start),
        )
        if failed:
            raise MemoryError('acbb_phase_start: out of memory')
        return ring, start

    def _table_arguments(self, table, balls):
        """Return (rows, load, its arrays' addresses, the arrays) of a _PhaseTable, checked once.

        Cached for the last TABLES_CACHED tables used (a replay starts some 80 batches from
        each), replaced by one assignment (a signature job may run in another thread). The
        cache holds at most that many tables the model may have dropped already.
        """
        cached = self._table_cache
        for known, known_balls, arguments in cached:
            if known is table and known_balls == balls:
                return arguments
        rows = len(table.phase)
        arrays = [
            _c_array(a)
            for a in (
                table.phase,
                table.ring,
                table.balls,
                table.compliance,
                table.maps,
                table.sensitivity,
                table.load,
            )
        ]
        _check('phase', arrays[0], (rows,), np.float64)
        _check('ring', arrays[1], (rows, 5), np.float64)
        _check('balls', arrays[2], (rows, balls, 4), np.float64)
        _check('compliance', arrays[3], (rows, 5, 5), np.float64)
        _check('maps', arrays[4], (rows, 5, 2, balls), np.float64)
        _check('sensitivity', arrays[5], (rows, balls, 2, 2), np.float64)
        _check('load', arrays[6], (5,), np.float64)
        arguments = (rows, arrays[6], tuple(_address(a) for a in arrays), arrays)
        self._table_cache = ((table, balls, arguments),) + cached[: TABLES_CACHED - 1]
        return arguments


def _check(name, array, shape, dtype):
    """Refuse what the C code would misread: another shape, type or memory order."""
    if array.shape != shape or array.dtype != dtype or not array.flags.c_contiguous:
        raise ValueError(
            f'{name} must be C-contiguous {np.dtype(dtype).name} {shape}, '
            f'got {array.dtype.name} {array.shape}'
        )
