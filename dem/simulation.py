"""The particle simulation: state, stepping, water content, checkpoints (eqs. 7-16)."""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import taichi as ti
from scipy.spatial import cKDTree

from dem import columns, forces, runtime
from dem import kernels as K
from dem.config import DEMConfig
from dem.neighbours import PAD_BELOW, NeighbourList
from dem.params import kernel_params
from dem.state import STATE_ARRAYS, Params, State, nbytes
from dem.terrain import B_LEFT, B_NONE
from dem.workers import ALL, ONE, WorkerChooser

log = logging.getLogger(__name__)

INTEGRATORS = {"euler": K.EULER, "heun": K.HEUN, "verlet": K.VERLET}

PATHS = {"serial": K.SERIAL, "threads": K.THREADS, "parallel": K.PARALLEL}
# From this particle count on the auxiliary kernels (refresh, pair sums, neighbour scan) use
# parallel loops on the CPU paths too (their ~75 us launch then pays, docs/model.md (dem)).
PARALLEL_FROM = 20000
# Below this particle count the CPU default is the serial path: the threads path costs a
# thread-pool wake-up (~75 us) per call and a few us of waiting per step.
THREADS_FROM = 1500


class _HostArray(np.ndarray):
    """A NumPy array standing in for a ``ti.ndarray`` on the CPU backend (same methods).

    Taichi passes a C-contiguous NumPy array to a kernel's ndarray parameter zero-copy on CPU,
    so state uploads and reads are plain memory copies instead of a copy kernel launch each
    (~0.3-0.5 ms per transfer inside the coupled loop, measured; the kernels are the same).
    """

    def from_numpy(self, a: np.ndarray) -> None:
        self[...] = a

    def to_numpy(self) -> np.ndarray:
        return np.asarray(self).copy()


_NP_DTYPES = {ti.f64: np.float64, ti.i32: np.int32, ti.i64: np.int64}

#: the largest accepted time step (model units: diameter D = 1, g = 1, so sqrt(D / g) = 1 is
#: the time a particle takes to fall its own size). A stable explicit step is far below 1
#: (``dem.stability.max_stable_dt``, which the scene loader applies: 0.1 of the critical
#: DEM step, ~1e-2 for Table 1); 1e3 only refuses steps no force model can use while leaving
#: ``steps * dt`` and ``v * dt`` far from overflow.
DT_MAX = 1e3
#: two centres closer than this fraction of their contact distance (sigma = D for eq. 10,
#: R_i + R_j for eq. 11) are refused: the pair force ~ (r / sigma)^-2 is singular at r = 0
#: (two particles at one position gained a kinetic energy of 6e21 in 200 steps).
COINCIDENT_FRACTION = 1e-3


def _is_integer(v: object) -> bool:
    """An int or NumPy integer (a 0-d integer array from a checkpoint too), never a bool."""
    if isinstance(v, (bool, np.bool_)):
        return False
    if isinstance(v, (int, np.integer)):
        return True
    return isinstance(v, np.ndarray) and v.ndim == 0 and v.dtype.kind in "iu"


def _coincident_pair(x: np.ndarray, r: np.ndarray, config: DEMConfig
                     ) -> tuple[int, int, float, float] | None:
    """(i, j, distance, limit) of the closest pair with |x_i - x_j| < COINCIDENT_FRACTION *
    sigma_ij, or None. A k-d tree query of the pairs within the largest such limit."""
    if len(x) < 2:
        return None
    eq10 = config.force == "eq10"
    reach = COINCIDENT_FRACTION * (config.diameter if eq10 else 2.0 * float(r.max()))
    # an unbalanced tree builds in half the time (50 vs 96 ms at N = 3e5) and answers the same
    pairs = cKDTree(x, balanced_tree=False).query_pairs(reach, output_type="ndarray")
    if not len(pairs):
        return None
    i, j = pairs[:, 0], pairs[:, 1]
    dist = np.linalg.norm(x[i] - x[j], axis=1)
    limit = COINCIDENT_FRACTION * (np.full(len(i), config.diameter) if eq10 else r[i] + r[j])
    bad = np.flatnonzero(dist < limit)
    if not bad.size:
        return None
    k = bad[np.lexsort((j[bad], i[bad], dist[bad]))[0]]
    a, b = sorted((int(i[k]), int(j[k])))
    return a, b, float(dist[k]), float(limit[k])


def _as_array(name: str, a: object, shape: tuple[int, ...], positive: bool = False) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values (valid range: finite numbers)")
    if positive and arr.size and arr.min() <= 0:
        raise ValueError(f"{name} has min {arr.min()!r}, outside the valid range (0, inf)")
    return arr.copy()


def _use_host_arrays(host_arrays: bool | None) -> bool:
    """Whether the kernel arrays are NumPy arrays (the default on CPU; refused elsewhere)."""
    host = (runtime.arch() == "cpu") if host_arrays is None else bool(host_arrays)
    if host and runtime.arch() != "cpu":
        raise ValueError(f"host_arrays=True is invalid on arch={runtime.arch()!r} "
                         "(valid: the cpu backend only)")
    return host


def _checked_config(config: DEMConfig | None) -> DEMConfig:
    config = DEMConfig() if config is None else config
    if not isinstance(config, DEMConfig):
        raise ValueError(f"config={config!r} is not a DEMConfig")
    return config


def _check_run_options(integrator: str, dt: float, seed: int) -> None:
    """Refuse an unknown integrator, a step outside (0, DT_MAX] and a seed outside [0, 2^32)."""
    if not isinstance(integrator, str) or integrator not in INTEGRATORS:
        raise ValueError(f"integrator={integrator!r} is not one of {sorted(INTEGRATORS)}")
    if not (isinstance(dt, (int, float)) and not isinstance(dt, bool)
            and 0 < dt <= DT_MAX):  # NaN fails the comparison
        raise ValueError(f"dt={dt!r} is outside the valid range (0, {DT_MAX:g}] (a finite "
                         "number; DT_MAX in model units, see dem.simulation.DT_MAX)")
    if not (_is_integer(seed) and 0 <= seed < 2**32):
        raise ValueError(f"seed={seed!r} is outside the valid range [0, 2**32) (an integer)")


def _checked_particles(positions: object, radii: object, masses: object, config: DEMConfig
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x (N, 3), r (N,), m (N,)) as float64 copies; refuses wrong shapes, non-finite values,
    radii or masses <= 0, coincident centres and, on a terrain with NODATA walls, radii
    larger than a cell."""
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or len(x) < 1:
        raise ValueError(f"positions has shape {x.shape}, expected (N, 3) with N >= 1")
    n = len(x)
    x = _as_array("positions", x, (n, 3))
    r = _as_array("radii", radii, (n,), positive=True)
    m = _as_array("masses", masses, (n,), positive=True)
    close = _coincident_pair(x, r, config)
    if close is not None:
        i, j, dist, limit = close
        raise ValueError(
            f"positions[{i}] and positions[{j}] are {dist!r} apart, outside the valid range "
            f"[{limit:g}, inf) ({COINCIDENT_FRACTION:g} x their contact distance): the pair "
            "force ~ r^-2 is singular for coincident particles")
    t = config.terrain
    if t is not None and t.has_walls and float(r.max()) > t.cellsize:
        raise ValueError(f"radii has max {float(r.max())!r} > terrain cellsize "
                         f"{t.cellsize!r}: NODATA walls are felt from the 8 neighbour cells "
                         "only (valid: radii <= cellsize, or nodata='hole')")
    return x, r, m


def _with_container(config: DEMConfig, x: np.ndarray, r: np.ndarray) -> DEMConfig:
    """``config`` with the container's length and width filled in where unset: a terrain's
    extent, else the particles' reach in x and y."""
    t = config.terrain
    if t is not None and (config.container_length is None
                          or config.container_width is None):
        # (no container on a terrain: the extent bounds the domain; recorded as its size)
        xmin, xmax, ymin, ymax = t.extent
        config = config.replace(container_length=config.container_length or xmax - xmin,
                                container_width=config.container_width or ymax - ymin)
    if config.container_length is None or config.container_width is None:
        config = config.replace(
            container_length=config.container_length or float((x[:, 0] + r).max()),
            container_width=config.container_width or float((x[:, 1] + r).max()))
    return config


def _chosen_path(path: str | None, half: bool, n: int) -> str:
    """The step path: ``path``, or for None "parallel" off the CPU, "serial" for the half list
    or below THREADS_FROM particles, "threads" else; refuses combinations that cannot run."""
    if path is None:
        if runtime.arch() != "cpu":
            path = "parallel"
        elif half or n < THREADS_FROM:
            path = "serial"
        else:
            path = "threads"
    if not isinstance(path, str) or path not in PATHS:
        raise ValueError(f"path={path!r} is not one of {sorted(PATHS)}")
    if path == "threads" and runtime.arch() != "cpu":  # spin-waits need CPU threads
        raise ValueError(f"path='threads' is invalid on arch={runtime.arch()!r} "
                         "(valid: 'parallel' or 'serial')")
    if half and path != "serial":
        raise ValueError(f"half_list=True is invalid with path={path!r} "
                         "(valid: path='serial' or None)")
    return path


class Simulation:
    """Particles on the inclined plane (or a height field, ``DEMConfig.terrain``), advanced by
    eq. (14) ``euler``, eq. (15) ``heun`` or a velocity Verlet ``verlet``, with the triggering
    of eqs. (7)-(9) and forces of eqs. (10)-(13).

    Water content arrives per particle through :meth:`set_water_content`; all random parameter
    variations are counter-based hashes of ``seed``, so runs are reproducible and a checkpoint
    (:meth:`state` / :meth:`load_state`) continues bit-identically.

    Wet mass, Mohr-Coulomb threshold and mu_D are evaluated per particle and step inside the
    step kernels from theta(t), linear in time between two :meth:`set_water_content` calls.
    On the CPU backend the kernel arrays are NumPy arrays (passed to Taichi zero-copy).

    ``path``: how a call of :meth:`step` runs its steps: ``"serial"`` (many steps per kernel
    call, one thread), ``"threads"`` (many steps per kernel call shared by every CPU thread,
    which wait for each other between steps; no launch per step) or ``"parallel"`` (one kernel
    call with parallel loops per step, the GPU way).  ``None`` picks ``"parallel"`` off the
    CPU, ``"threads"`` on the CPU from ``THREADS_FROM`` particles (whatever the core count, so
    a scene gives the same bits on any CPU machine), ``"serial"`` below.  Each path is
    deterministic; the threads path gives the same bits for every thread count; the paths
    agree with each other to round-off (:mod:`dem.kernels`).  ``half_list=True``
    (serial path only) lists each pair once and applies
    +F / -F to both members (F_ij = -F_ji by construction); it agrees with the full list to
    round-off (another summation order) and is off by default because on the measured CPU
    its scatter costs more than the halved pair work saves (docs/model.md (dem)).  ``arch`` is
    passed to :func:`dem.runtime.init` (the first caller decides).  ``reuse_pair_sums=False``
    recomputes every pair-force sum every step (a diagnostic: the reuse is bit-neutral).
    ``host_arrays``: ``None`` = NumPy-backed kernel arrays on CPU, ``ti.ndarray`` elsewhere;
    ``False`` forces ``ti.ndarray`` on CPU too (the GPU code path; same bits).
    """

    def __init__(self, positions: np.ndarray, radii: np.ndarray, masses: np.ndarray,
                 config: DEMConfig | None = None, integrator: str = "euler", dt: float = 1e-3,
                 seed: int = 0, arch: str | None = None, *, path: str | None = None,
                 reuse_pair_sums: bool = True, host_arrays: bool | None = None,
                 half_list: bool | None = None) -> None:
        runtime.init(arch)
        self._host = _use_host_arrays(host_arrays)
        config = _checked_config(config)
        _check_run_options(integrator, dt, seed)
        x, r, m = _checked_particles(positions, radii, masses, config)
        config = _with_container(config, x, r)
        self._set_options(config, integrator, dt, seed, len(x), half_list, reuse_pair_sums)
        self.path = _chosen_path(path, self._half, self.n)
        self._path = PATHS[self.path]
        # the one-off kernels (refresh, pair sums, list scan) loop serially for small N on CPU
        self._serial = self.path == "serial" or (self.path == "threads" and self.n < PARALLEL_FROM)
        self._init_host_state(x, r, m)
        self._allocate_state()
        self._init_tickets()
        self._upload_initial_state(x, r)
        self._set_params()
        self._nl = self._new_neighbour_list()
        self._update_material()
        self._nl.build(self._st, 0)
        self._refresh(set_mobility=True)

    # ------------------------------------------------------------------ construction
    def _set_options(self, config: DEMConfig, integrator: str, dt: float, seed: int, n: int,
                     half_list: bool | None, reuse_pair_sums: bool) -> None:
        """The checked configuration and the kernels' template choices."""
        self.config = config
        self.integrator = integrator
        self.dt = float(dt)
        self.seed = int(seed)
        self.n = n
        self._kind = K.EQ10 if config.force == "eq10" else K.EQ11
        self._int = INTEGRATORS[integrator]
        self._half = False if half_list is None else bool(half_list)
        #: the kernels' ``terrain`` template argument (dem.base): a planar scene compiles none
        #: of the terrain code
        self._terrain = config.terrain is not None
        self._reuse = bool(reuse_pair_sums)

    def _init_host_state(self, x: np.ndarray, r: np.ndarray, m: np.ndarray) -> None:
        """The host-side state at step 0: counters, dry particles, the per-particle random
        number of the cohesion law and the depth below the initial surface."""
        n, config = self.n, self.config
        self._steps = 0
        self._slot = 0
        self._pending = False  # a neighbour rebuild is due before the next step
        self._cache: dict[str, np.ndarray] = {}
        self._radii = r
        self._masses = m
        self._theta = np.zeros(n)  # theta set at step self._wstep
        self._rate = np.zeros(n)  # d theta / dt after it
        self._wstep = 0
        self._until: int | None = None  # steps after wstep the threshold bound covers
        self._hold: np.ndarray | None = None  # held at rest while the step is below this
        self._p0: np.ndarray | None = None  # fixed pore-pressure force (eq. 7's F_s)
        self._rn1 = columns.column_uniform(x, config.column_spacing, self.seed)
        self._depth = columns.depth_below_surface(x, r, config.column_spacing)

    def _allocate_state(self) -> None:
        """Every kernel array of dem.state.STATE_ARRAYS, as self._<name>, and their pack."""
        n = self.n
        nh = n if self._half else 1  # only the half list uses dirty and fsum
        nt = n if self.config.terrain is not None else 1  # only a terrain uses gcache
        self._arrays = {a.name: self._array(a.dtype, a.shape(n, nh, nt)) for a in STATE_ARRAYS}
        for name, a in self._arrays.items():
            setattr(self, "_" + name, a)
        self._st = State(**self._arrays)

    def _init_tickets(self) -> None:
        """The threads path's work tickets (all threads, and one worker) and its chooser."""
        n = self.n
        threads = runtime.threads()
        self._ticket_init = np.zeros(K.N_TICKETS, dtype=np.int64)
        self._ticket_init[K.T_CHUNKS] = threads * min(max(n // 20000, 1), 8)  # per phase
        self._ticket_init[K.T_ENTRIES] = 1024 * threads
        self._ticket_init[K.T_GATE] = 1  # phase 0 (step 0's first phase, T_PLAN + 0) is open
        # the threads path with one worker: the same phases in order, the same bits
        self._ticket_one = self._ticket_init.copy()
        self._ticket_one[K.T_CHUNKS] = 1
        self._ticket_one[K.T_ENTRIES] = 1
        #: all threads or one per call, whichever is faster now (dem.workers)
        self.workers = WorkerChooser("auto" if self.path == "threads" and threads > 1 else "all")

    def _upload_initial_state(self, x: np.ndarray, r: np.ndarray) -> None:
        """Both slots at rest at ``x``, nobody mobile or triggered, those out of the domain
        marked left, no rebuild flagged, empty force and contact caches."""
        n = self.n
        self._pos.from_numpy(np.stack([x, x]))
        zeros = np.zeros((2, n, 3))
        self._vel.from_numpy(zeros)
        self._acc.from_numpy(zeros)
        self._mobile.from_numpy(np.zeros(n, dtype=np.int32))
        self._bstate.from_numpy(np.where(self._outside(x), B_LEFT, B_NONE).astype(np.int32))
        self._trig.from_numpy(np.full(n, np.inf))
        self._radius.from_numpy(r)
        self._flags.from_numpy(np.full(K.N_FLAGS, K.NO_REBUILD, dtype=np.int64))
        self._fcache.from_numpy(np.zeros((n, 3)))
        self._ctime.from_numpy(np.full((n, 2), -1, dtype=np.int64))

    def _new_neighbour_list(self) -> NeighbourList:
        """The (empty) neighbour list: capacity halved for the half list, rows padded on the
        CPU's full list below PAD_BELOW particles."""
        cap = self.config.max_neighbours // 2 + 4 if self._half else self.config.max_neighbours
        # the list scan runs in parallel on the threads path (rebuild 1.25 -> 0.9 ms at N = 3000)
        pad = 8 if runtime.arch() == "cpu" and not self._half and self.n < PAD_BELOW else 1
        return NeighbourList(self.n, self._reach(), cap, serial=self.path == "serial",
                             half=self._half, pad=pad)

    # ------------------------------------------------------------------ setup helpers
    def _array(self, dtype: object, shape: tuple[int, ...]):
        """A kernel array: NumPy-backed on CPU (zero-copy transfers), ``ti.ndarray`` else."""
        if not self._host:
            return ti.ndarray(dtype, shape=shape)
        comps = {id(K.vec3): (3,), id(K.vec4): (4,)}.get(id(dtype))
        if comps is None:
            return np.zeros(shape, dtype=_NP_DTYPES[dtype]).view(_HostArray)
        return np.zeros(shape + comps, dtype=np.float64).view(_HostArray)

    def _reach(self) -> float:
        c = self.config
        if c.force == "eq10":
            cut = c.interaction_range
        else:
            cut = c.interaction_range / c.diameter * 2.0 * float(self._radii.max())
        return cut + c.skin

    def _set_params(self) -> None:
        """The kernels' parameter pack from the registry (:func:`dem.params.kernel_params`)
        and the terrain's patch coefficients and cell codes (1 x 1 zeros on the plane)."""
        reals, switches = kernel_params(self.config, self.dt, reuse_pair_sums=self._reuse)
        self._prm = self._array(ti.f64, reals.shape)
        self._switch = self._array(ti.i32, switches.shape)
        self._prm.from_numpy(reals)
        self._switch.from_numpy(switches)
        t = self.config.terrain
        if t is None:
            surf, cell = np.zeros((1, 1, 4)), np.zeros((1, 1), dtype=np.int32)
        else:
            surf, cell = t.kernel_arrays()
        self._surf = self._array(K.vec4, surf.shape[:2])
        self._cell = self._array(ti.i32, cell.shape)
        self._surf.from_numpy(surf)
        self._cell.from_numpy(cell)
        self._pm = Params(real=self._prm, switch=self._switch, surf=self._surf, cell=self._cell)

    def _outside(self, x: np.ndarray) -> np.ndarray:
        """(N,) bool: positions out of the domain (outside the terrain's extent, over a hole or
        inside a wall cell); all False on the plane."""
        t = self.config.terrain
        if t is None:
            return np.zeros(len(x), dtype=bool)
        from dem.terrain import CELL_OUT

        return t.code_at(x[:, 0], x[:, 1]) == CELL_OUT

    def _update_material(self) -> None:
        """Upload the per-particle constants of eqs. (7), (8): dry mass, depth, c_k; the step
        kernels compute wet mass, Mohr-Coulomb threshold and mu_D weight from them and theta."""
        c = self.config
        self._ck = forces.cohesion_coefficient(self._rn1, self._depth, c)
        w = 1.0 if c.water else 0.0  # dry: theta enters nothing
        # the bound holds for the smallest cosine of the local slope (a terrain: over the grid)
        cos = math.cos(c.slope) if c.terrain is None else c.terrain.min_cos()
        a = self._masses * c.g * cos
        self._bound_consts = (a, w * (a - c.k_p * self._masses * c.g * self._depth),
                              self._masses * c.g, self._masses * c.g * (1.0 + c.k_p * self._depth),
                              math.tan(c.friction_angle), w * c.k_c)
        p0 = np.zeros(self.n) if self._p0 is None else self._p0
        self._const.from_numpy(np.stack([self._masses, self._depth, self._ck, p0], axis=1))
        self._upload_water()

    def _threshold_bound(self) -> tuple[np.ndarray, np.ndarray]:
        """A lower bound of F_s + C' over steps wstep .. wstep + until (eqs. 7, 8), for ever
        where the rate is 0 (theta held), and none (last step -1) otherwise.

        theta(t) is linear (clipped at 0, so monotone) over the interval: it lies between its
        end values; F_s is linear in theta (clipped at 0), so its minimum is at an end; C' is
        smallest at the largest theta. A relative 1e-9 and an absolute 1e-12 x (M g + p + c_k)
        margin cover the kernel's round-off, so ``demand < bound`` implies
        ``demand < F_s + C'`` as the kernel evaluates it: the bound changes no decision.
        """
        a, b, mg, mgk, tanf, kc = self._bound_consts
        held = self._rate == 0.0  # constant theta: the bound holds for ever
        horizon = 0 if self._until is None else self._until
        lo = self._theta  # >= 0
        hi = np.maximum(lo + self._rate * (horizon * self.dt), 0.0)
        lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
        # F_s = max(a + b theta, 0) tan(phi'), a = m g cos(phi), b = a - k_p m g z
        a_p = a if self._p0 is None else a - self._p0
        f_s = np.maximum(a_p + b * np.where(b >= 0, lo, hi), 0.0) * tanf
        bound = f_s + self._ck * np.exp(-kc * hi)
        margin = 1e-12 * (self._ck + mg + mgk * hi)
        last = np.where(held, np.inf, -1.0 if self._until is None
                        else float(self._wstep + self._until))
        bound = bound * (1.0 - 1e-9) - margin
        if self._hold is not None:  # a held particle rests whatever its demand (hold())
            on = self._hold > self._steps
            bound = np.where(on, np.inf, bound)
            last = np.where(on, self._hold - 1.0, last)
        return bound, last

    def _upload_water(self) -> None:
        buf = getattr(self, "_water_buf", None)
        if buf is None:
            buf = self._water_buf = np.empty((self.n, 4))
        buf[:, 0] = self._theta
        buf[:, 1] = self._rate
        buf[:, 2], buf[:, 3] = self._threshold_bound()
        self._water.from_numpy(buf)

    def _refresh(self, set_mobility: bool) -> None:
        self._cache.clear()
        K.refresh(self._st, self._nl.pack, self._pm, self._wstep, self._slot, self._steps,
                  self.seed, int(set_mobility), self._kind, self._serial, self._half,
                  self._terrain)

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        """Advance ``n`` time steps (one kernel call on the serial and threads paths, which
        rebuild the neighbour list inside it, one per step on the parallel path)."""
        if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 0):
            raise ValueError(f"n={n!r} is outside the valid range [0, inf) (an integer)")
        remaining = int(n)
        self._cache.clear()
        if remaining and self._pending:  # only after loading a state taken mid-rebuild
            self._nl.build(self._st, self._slot)
            self._pending = False
        many = self._path != K.PARALLEL
        run = K.RUNS[self._path]
        chooser = self.workers if self._path == K.THREADS else None
        while remaining > 0:
            nl = self._nl
            way = chooser.pick() if chooser is not None else ALL
            if many:
                self._tickets.from_numpy(self._ticket_one if way == ONE else self._ticket_init)
            t0 = time.perf_counter()
            ret = run(self._st, nl.pack, self._pm, self._wstep, self._slot, self._steps,
                      remaining if many else 1, self.seed, self._kind, self._int, self._half,
                      self._terrain)
            if chooser is not None:
                chooser.record(way, ret // 2, time.perf_counter() - t0)
            if many:  # lists the call rebuilt itself
                nl.builds += int(self._tickets.to_numpy()[K.T_BUILDS])
            done = ret // 2
            self._steps += done
            self._slot = (self._slot + done) % 2
            remaining -= done
            if ret % 2:
                self._nl.build(self._st, self._slot)

    # ------------------------------------------------------------------ water and depth
    def set_water_content(self, theta: np.ndarray, rate: np.ndarray | None = None, *,
                          until: int | None = None) -> None:
        """Per-particle gravimetric water content theta (>= 0) of eqs. (7), (8), (13), from now
        on linear in time: theta_i(t) = max(theta_i + rate_i (t - t_set), 0), t_set = now.

        ``rate=None`` holds theta constant (zero-order hold) and, for Heun / Verlet, recomputes
        the stored acceleration a(t) with the new wet mass. A ``rate`` (d theta / dt per
        particle, any sign) continues a piecewise linear theta(t): when the handed theta equals
        the previous interpolation's value now (to 1e-9, round-off of the caller's
        interpolation), a(t) stays valid and no force evaluation is spent; a jump recomputes
        it as the hold does. Wet mass, threshold F_s + C' and mu_D are evaluated
        per particle and step inside the step kernel; this call only uploads arrays.

        ``until`` (steps, optional) is a pure performance hint: the caller expects to call
        again within that many steps. A lower bound of F_s + C' over them is computed here,
        and a resting particle whose demand is below it skips the exp of C' per step. The
        results are bit-identical with or without it.
        """
        th = _as_array("theta", theta, (self.n,))
        if th.size and th.min() < 0:
            raise ValueError(f"theta has min {th.min()!r}, outside the valid range [0, inf)")
        rt = np.zeros(self.n) if rate is None else _as_array("rate", rate, (self.n,))
        if until is not None and not (isinstance(until, (int, np.integer))
                                      and not isinstance(until, bool) and until >= 0):
            raise ValueError(f"until={until!r} is outside the valid range [0, inf) (an integer)")
        self._until = None if until is None else int(until)
        jump = rate is None
        if not jump and self._int != K.EULER:  # continuous theta(t) keeps a(t) valid
            now = self.theta
            jump = bool(th.size) and float(np.max(np.abs(th - now))) > 1e-9 * (
                1.0 + float(np.max(th)))
        self._theta = th
        self._rate = rt
        self._wstep = self._steps
        self._upload_water()
        self._cache.clear()
        if jump and self._int != K.EULER:
            self._refresh(set_mobility=False)

    def hold(self, until_step: np.ndarray) -> None:
        """Hold particle i at rest (x fixed, v = 0, not mobile) at every step evaluated before
        ``until_step[i]`` whatever its forces; from that step on eq. (9) decides as for any
        particle. 0 (or any step already passed): not held. Used for a release at a given time
        (a failed cell's soil, coupling.trigrs.runout): a held particle still exerts its pair
        forces, so it is an obstacle until released. Needs ``config.triggering`` (the rest test
        of eq. 9 is what holds it). Stored in :meth:`state`."""
        if not self.config.triggering:
            raise ValueError("hold() needs config.triggering=True (eq. 9's rest test holds the "
                             "particles)")
        h = np.asarray(until_step)
        if h.shape != (self.n,) or not np.issubdtype(h.dtype, np.integer) or (
                h.size and h.min() < 0):
            raise ValueError(f"until_step must be ({self.n},) integers >= 0 (got shape "
                             f"{h.shape}, dtype {h.dtype})")
        self._hold = h.astype(np.int64).copy()
        self._upload_water()
        self._refresh(set_mobility=True)  # a held particle's a(t) and mobility now

    @property
    def held_until(self) -> np.ndarray:
        """The step from which each particle is free (:meth:`hold`; zeros: none held)."""
        return np.zeros(self.n, dtype=np.int64) if self._hold is None else self._hold.copy()

    def set_pore_pressure(self, p0: np.ndarray) -> None:
        """A fixed pore-pressure force p0_i >= 0 per particle, subtracted from the normal load
        in F_s of eq. (7): F_s = max(M g cos - k_p theta m g z - p0, 0) tan(phi'). Eq. (8)'s
        pressure from theta still acts; p0 carries a pore pressure known from elsewhere (the
        pressure head of a failed cell, coupling.trigrs.runout). Stored in :meth:`state`."""
        p = _as_array("p0", p0, (self.n,))
        if p.size and p.min() < 0:
            raise ValueError(f"p0 has min {p.min()!r}, outside the valid range [0, inf)")
        self._p0 = p.copy()
        self._update_material()
        self._cache.clear()

    @property
    def pore_pressure_force(self) -> np.ndarray:
        """p0 of :meth:`set_pore_pressure` (zeros where none was set)."""
        return np.zeros(self.n) if self._p0 is None else self._p0.copy()

    def set_depth(self, depth: np.ndarray) -> None:
        """Override the depth below the initial surface (pore pressure eq. 8, cohesion)."""
        d = _as_array("depth", depth, (self.n,))
        if d.size and d.min() < 0:
            raise ValueError(f"depth has min {d.min()!r}, outside the valid range [0, inf)")
        self._depth = d
        self._update_material()

    # ------------------------------------------------------------------ views
    def _read(self, name: str) -> np.ndarray:
        """Device array -> numpy, cached until the state changes (each read is a kernel)."""
        if name not in self._cache:
            src = getattr(self, "_" + name)
            if isinstance(src, _HostArray):  # copy only the current slot
                arr = np.asarray(src[self._slot] if src.ndim == 3 else src).copy()
            else:
                arr = src.to_numpy()
                arr = arr[self._slot] if arr.ndim == 3 else arr
            self._cache[name] = arr
        return self._cache[name].copy()

    @property
    def positions(self) -> np.ndarray:
        """Centres (N, 3) in the plane's frame, or the terrain's global frame (copy); a
        particle that left the domain stays where it was found out."""
        return self._read("pos")

    @property
    def velocities(self) -> np.ndarray:
        """Velocities (N, 3) (copy)."""
        return self._read("vel")

    @property
    def accelerations(self) -> np.ndarray:
        """Accelerations of the last force evaluation (N, 3) (copy)."""
        return self._read("acc")

    @property
    def mobile(self) -> np.ndarray:
        """Eq. (9) state of the latest evaluation: True = in motion (copy)."""
        return self._read("mobile").astype(bool)

    @property
    def trigger_times(self) -> np.ndarray:
        """First time each particle became mobile, ``inf`` if never (copy)."""
        return self._read("trig")

    @property
    def radii(self) -> np.ndarray:
        return self._radii.copy()

    @property
    def masses(self) -> np.ndarray:
        """Dry masses m_i (copy)."""
        return self._masses.copy()

    @property
    def wet_masses(self) -> np.ndarray:
        """M_i = m_i (1 + theta_i) (eq. 7) at the current time."""
        return forces.wet_mass(self._masses, self.theta, self.config)

    @property
    def theta(self) -> np.ndarray:
        """Water content at the current time, theta_i + rate_i (t - t_set) clipped at 0."""
        return forces.interpolated_theta(self._theta, self._rate,
                                         (self._steps - self._wstep) * self.dt)

    @property
    def theta_rate(self) -> np.ndarray:
        """d theta_i / dt of the latest :meth:`set_water_content` (zeros for a hold)."""
        return self._rate.copy()

    def material(self, step: int | None = None) -> np.ndarray:
        """(M_i, F_s + C', exp(-k_theta theta_i)) per particle at ``step`` (default: now), as
        the step kernels evaluate them (eqs. 7, 8, 13), shape (N, 3)."""
        s = self._steps if step is None else int(step)
        out = ti.ndarray(K.vec3, shape=(self.n,))
        K.material(self._st, self._pm, s, self._wstep, self._slot, out, self._terrain)
        return out.to_numpy()

    @property
    def depth(self) -> np.ndarray:
        """Depth below the surface of the initial layer (eq. 8's z)."""
        return self._depth.copy()

    @property
    def cohesion_coefficient(self) -> np.ndarray:
        """c_k of each particle (Section 3, with the depth law)."""
        return self._ck.copy()

    @property
    def threshold(self) -> np.ndarray:
        """F_s + C' of eq. (9) for each particle at the current time (NumPy, eqs. 7, 8; on a
        terrain with the local slope under each particle)."""
        cos = None
        if self.config.terrain is not None:
            x = self.positions
            cos = self.config.terrain.normal(x[:, 0], x[:, 1])[:, 2]
        return forces.mohr_coulomb_threshold(self._masses, self.theta, self._depth, self._ck,
                                             self.config, cos, self.pore_pressure_force)

    @property
    def left_domain(self) -> np.ndarray:
        """(N,) bool: particles that left the terrain's extent or fell into a hole (frozen,
        no longer integrated, no forces; all False on the plane)."""
        return self._read("bstate") == B_LEFT

    @property
    def left_count(self) -> int:
        """How many particles have left the domain."""
        return int(self.left_domain.sum())

    @property
    def time(self) -> float:
        return self._steps * self.dt

    @property
    def steps(self) -> int:
        return self._steps

    @property
    def neighbour_builds(self) -> int:
        """How many times the neighbour list was built."""
        return self._nl.builds

    def kinetic_energy(self) -> float:
        """Sum of M_i |v_i|^2 / 2 with the wet mass (particles in the domain)."""
        v = self.velocities
        e = self.wet_masses * (v * v).sum(axis=1)
        if self.config.terrain is not None:
            e = e[~self.left_domain]
        return float(0.5 * e.sum())

    def pair_forces(self) -> np.ndarray:
        """sum_j F_ij for every particle at the current positions (eqs. 10/11, 16)."""
        out = ti.ndarray(K.vec3, shape=(self.n,))
        K.pair_sums(self._st, self._nl.pack, self._pm, self._slot, out, self._kind,
                    self._serial, self._half)
        return out.to_numpy()

    def interacting_pairs(self) -> np.ndarray:
        """(i, j), i < j, of the neighbour list that lie within the cutoff of eq. (16) now."""
        p = self._nl.pairs()
        x = self.positions
        d = np.linalg.norm(x[p[:, 0]] - x[p[:, 1]], axis=1)
        cut = forces.cutoff(self.config, self._radii[p[:, 0]], self._radii[p[:, 1]])
        return p[d <= cut]

    def memory_bytes(self) -> int:
        """Bytes of every array this simulation holds now: the kernel arrays (state, parameters,
        neighbour list and hash table) and the host copies, each counted from its allocation."""
        kernel = sum(nbytes(a) for a in self._arrays.values())
        kernel += nbytes(self._prm) + nbytes(self._switch) + nbytes(self._surf) + nbytes(
            self._cell)
        host = sum(a.nbytes for a in (self._radii, self._masses, self._theta, self._rate,
                                      self._rn1, self._depth, self._ck, self._ticket_init,
                                      getattr(self, "_water_buf", None)) if a is not None)
        return kernel + host + self._nl.memory_bytes()

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> dict[str, np.ndarray | int | float | str]:
        """Everything needed to continue bit-identically (with the same config and arch)."""
        return {
            "positions": self.positions, "velocities": self.velocities,
            "accelerations": self.accelerations, "mobile": self._mobile.to_numpy(),
            "trigger_times": self.trigger_times, "reference_positions": self._xref.to_numpy(),
            "radii": self.radii, "masses": self.masses, "theta": self._theta.copy(),
            "theta_rate": self._rate.copy(), "theta_step": self._wstep,
            "theta_until": -1 if self._until is None else self._until,
            "depth": self.depth, "rn1": self._rn1.copy(), "steps": self._steps, "dt": self.dt,
            "seed": self.seed, "integrator": self.integrator,
            "rebuild_pending": int(self._pending), "left_domain": self.left_domain,
            **({} if self._hold is None else {"hold_until": self._hold.copy()}),
            **({} if self._p0 is None else {"pore_pressure": self._p0.copy()}),
        }

    _STATE_KEYS = ("positions", "velocities", "accelerations", "mobile", "trigger_times",
                   "reference_positions", "radii", "masses", "theta", "depth", "rn1", "steps",
                   "dt", "seed", "integrator")

    def _check_state(self, state: dict) -> None:
        """Refuse, before anything is changed, a state with a missing key, an array of the
        wrong shape or with non-finite / out-of-range values, or a negative counter."""
        if not isinstance(state, dict):
            raise ValueError(f"state of type {type(state).__name__} is invalid (valid: the "
                             "dict of Simulation.state())")
        missing = [k for k in self._STATE_KEYS if k not in state]
        if missing:
            raise ValueError(f"state is missing {missing} (valid: the dict of "
                             "Simulation.state())")
        n = len(np.atleast_1d(np.asarray(state["radii"])))
        for key in ("positions", "velocities", "accelerations", "reference_positions"):
            _as_array(f"state[{key!r}]", state[key], (n, 3))
        for key in ("radii", "masses"):
            _as_array(f"state[{key!r}]", state[key], (n,), positive=True)
        for key, lo, hi in (("theta", 0.0, math.inf), ("depth", 0.0, math.inf),
                            ("rn1", 0.0, 1.0), ("theta_rate", -math.inf, math.inf),
                            ("pore_pressure", 0.0, math.inf), ("hold_until", 0.0, math.inf)):
            if key not in state:  # theta_rate: optional (older states hold theta constant)
                continue
            a = _as_array(f"state[{key!r}]", state[key], (n,))
            if a.size and (a.min() < lo or a.max() > hi):
                raise ValueError(f"state[{key!r}] has values in [{a.min()!r}, {a.max()!r}], "
                                 f"outside the valid range [{lo}, {hi}]")
        trig = np.asarray(state["trigger_times"], dtype=np.float64)
        if trig.shape != (n,):
            raise ValueError(f"state['trigger_times'] has shape {trig.shape}, expected {(n,)}")
        if np.any(np.isnan(trig)) or np.any(trig < 0):
            raise ValueError("state['trigger_times'] contains NaN or negative values (valid "
                             "range: [0, inf], inf = never triggered)")
        for key in ("mobile", "left_domain"):
            if key not in state:  # left_domain: optional (states of plane runs before it)
                continue
            mob = np.asarray(state[key])
            if mob.shape != (n,) or not np.all((mob == 0) | (mob == 1)):
                raise ValueError(f"state[{key!r}] (shape {mob.shape}) is invalid: expected "
                                 f"{(n,)} values in {{0, 1}}")
        steps = state["steps"]
        if not (_is_integer(steps) and steps >= 0):
            raise ValueError(f"state['steps']={steps!r} is outside the valid range [0, inf) "
                             "(an integer)")
        for key, lo, hi in (("theta_step", 0, int(steps)), ("theta_until", -1, None),
                            ("rebuild_pending", 0, 1)):
            if key not in state:
                continue
            v = state[key]
            ok = (_is_integer(v) or (key == "rebuild_pending" and isinstance(v, bool))) \
                and v >= lo and (hi is None or v <= hi)
            if not ok:
                raise ValueError(f"state[{key!r}]={v!r} is outside the valid range [{lo}, "
                                 f"{'inf)' if hi is None else f'{hi}]'} (an integer)")

    def load_state(self, state: dict[str, np.ndarray | int | float | str]) -> None:
        """Restore a :meth:`state` of a simulation with the same particle count and config."""
        n = self.n
        self._check_state(state)
        if np.shape(state["positions"]) != (n, 3):
            raise ValueError(f"state has {np.shape(state['positions'])[0]} particles, "
                             f"this simulation {n}")
        for key in ("dt", "seed", "integrator"):
            if state[key] != getattr(self, key):
                raise ValueError(f"state[{key!r}]={state[key]!r} differs from this simulation's "
                                 f"{getattr(self, key)!r}")
        radii = np.asarray(state["radii"], dtype=np.float64)
        if radii.shape != (n,) or radii.max() > self._radii.max():
            raise ValueError(f"state radii (max {radii.max()!r}) exceed this simulation's "
                             f"(max {self._radii.max()!r}): the neighbour reach would be wrong")
        self._cache.clear()
        self._slot = 0
        self._steps = int(state["steps"])

        def two(a: object) -> np.ndarray:
            a = np.asarray(a, dtype=np.float64)
            return np.stack([a, a])

        self._pos.from_numpy(two(np.asarray(state["positions"], dtype=np.float64)))
        self._vel.from_numpy(two(np.asarray(state["velocities"], dtype=np.float64)))
        self._acc.from_numpy(two(np.asarray(state["accelerations"], dtype=np.float64)))
        self._mobile.from_numpy(np.asarray(state["mobile"], dtype=np.int32))
        left = np.zeros(n, dtype=bool) if state.get("left_domain") is None else np.asarray(
            state["left_domain"], dtype=bool)
        self._bstate.from_numpy(np.where(left, B_LEFT, B_NONE).astype(np.int32))
        self._trig.from_numpy(np.asarray(state["trigger_times"], dtype=np.float64))
        self._radii = np.asarray(state["radii"], dtype=np.float64).copy()
        self._masses = np.asarray(state["masses"], dtype=np.float64).copy()
        self._radius.from_numpy(self._radii)
        self._theta = np.asarray(state["theta"], dtype=np.float64).copy()
        # states written before theta(t) was interpolated hold theta constant
        self._rate = np.asarray(state.get("theta_rate", np.zeros(n)), dtype=np.float64).copy()
        self._wstep = int(state.get("theta_step", self._steps))
        until = int(state.get("theta_until", -1))
        self._until = None if until < 0 else until
        self._depth = np.asarray(state["depth"], dtype=np.float64).copy()
        self._rn1 = np.asarray(state["rn1"], dtype=np.float64).copy()
        hold = state.get("hold_until")  # optional: a state without them holds none
        self._hold = None if hold is None else np.asarray(hold, dtype=np.int64).copy()
        p0 = state.get("pore_pressure")
        self._p0 = None if p0 is None else np.asarray(p0, dtype=np.float64).copy()
        self._update_material()
        self._xref.from_numpy(np.asarray(state["reference_positions"], dtype=np.float64))
        self._nl.build(self._st, 0, from_xref=True)
        self._pending = bool(state.get("rebuild_pending", 0))
