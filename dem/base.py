"""The base under a particle as Taichi funcs: the local surface frame, the extent and NODATA
cells of a height field (issue #14), the vertical NODATA walls.

On the inclined plane (``terrain=None``) the frame is (n, h) = ((0, 0, 1), z) and no cell is
looked up.  On a height field (:mod:`dem.terrain`) the patch of the bilinear interpolant under
(x, y) gives z_b, grad z_b and n with the formulas of :mod:`dem.terrain` (``pm.surf[jy, jx]``
= (a, b, c, d)), and h = (z - z_b) n_z is the distance from the tangent plane at the surface
point vertically below (exact on a planar patch).  The cell code (``pm.cell[iy, ix]``,
:data:`dem.terrain.CELL_OK` / ``CELL_NEAR_WALL`` / ``CELL_OUT``) says whether the particle is
over a valid cell, next to a NODATA wall, or out of the domain (outside the extent, over a
hole, inside a wall cell).

Whether the base is a terrain is the compile-time template argument ``terrain`` of these funcs
(``ti.static``; :class:`dem.Simulation` passes ``config.terrain is not None``): a planar
scene's kernels contain none of the terrain code and its constant frame folds into the
callers' expressions, one compiled variant per scene.  Inside the terrain's branches the
run-time switch ``S.TERRAIN`` (1 there) is still tested, as before the template argument: it
keeps the terrain kernels' code as it was (without it LLVM fuses the frame into its callers
differently, ``Simulation.material`` moved by an ulp), so a terrain scene's bits do not change.
"""

import taichi as ti

from dem.params import P, S
from dem.state import F_REBUILD, vec3, vec4
from dem.terrain import B_LEFT, B_NONE, B_OK, B_SEEN, B_WALL, CELL_NEAR_WALL, CELL_OK, CELL_OUT

__all__ = ["B_LEFT", "B_NONE", "B_OK", "B_SEEN", "B_WALL", "CELL_NEAR_WALL", "CELL_OK", "CELL_OUT",
           "base_code", "base_frame", "cell_code", "full_frame", "local_cos", "nodata_walls",
           "settle", "surface"]


@ti.func
def _patch(u: ti.f64, v: ti.f64, pm: ti.template()) -> vec4:
    """(b + d f_y, c + d f_x, z_b, 0) of the bilinear patch at grid coordinates
    u = (x - x0) / h, v (clamped): h times the gradient, and the height."""
    surf = ti.static(pm.surf)
    jx = ti.math.clamp(ti.floor(u, ti.i32), 0, surf.shape[1] - 1)
    jy = ti.math.clamp(ti.floor(v, ti.i32), 0, surf.shape[0] - 1)
    fx = u - jx
    fy = v - jy
    c = surf[jy, jx]
    bx = c[1] + c[3] * fy
    return vec4(bx, c[2] + c[3] * fx, c[0] + fx * bx + c[2] * fy, 0.0)


@ti.func
def _normal_frame(p: vec4, z: ti.f64, pm: ti.template()) -> vec4:
    """(n, h) from a :func:`_patch` result and the height z of the point."""
    inv = pm.real[P.TINV]
    gx = p[0] * inv
    gy = p[1] * inv
    nz = 1.0 / ti.sqrt(1.0 + gx * gx + gy * gy)
    return vec4(-gx * nz, -gy * nz, nz, (z - p[2]) * nz)


@ti.func
def _grid_uv(x: vec3, pm: ti.template()) -> ti.math.vec2:
    """(u, v) = ((x - x0) / h, (y - y0) / h), clamped to a band around the grid (so that
    floor fits an i32 for any position)."""
    inv = pm.real[P.TINV]
    cells = ti.static(pm.cell)
    return ti.math.vec2(
        ti.math.clamp((x[0] - pm.real[P.TX0]) * inv, -2.0, cells.shape[1] + 2.0),
        ti.math.clamp((x[1] - pm.real[P.TY0]) * inv, -2.0, cells.shape[0] + 2.0))


@ti.func
def surface(x: vec3, pm: ti.template(), terrain: ti.template()) -> vec4:
    """(n_x, n_y, n_z, h): the upward unit normal of the base under x and the distance of x
    from the base along it; (0, 0, 1, z) on the plane."""
    out = vec4(0.0, 0.0, 1.0, x[2])
    if ti.static(terrain):
        if pm.switch[S.TERRAIN] != 0:
            uv = _grid_uv(x, pm)
            out = _normal_frame(_patch(uv[0], uv[1], pm), x[2], pm)
    return out


@ti.func
def local_cos(n: vec3, pm: ti.template()) -> ti.f64:
    """cos of the local slope angle, -g_hat . n (g_hat the unit gravity direction of the
    frame): cos(phi) on the plane, n_z under vertical gravity."""
    return -(pm.real[P.GHX] * n[0] + pm.real[P.GHY] * n[1] + pm.real[P.GHZ] * n[2])


@ti.func
def _cell_of(x: vec3, pm: ti.template()) -> ti.math.ivec2:
    uv = _grid_uv(x, pm)
    return ti.math.ivec2(ti.floor(uv[0] + 0.5, ti.i32), ti.floor(uv[1] + 0.5, ti.i32))


@ti.func
def _wall(ix: ti.i32, iy: ti.i32, pm: ti.template()) -> ti.i32:
    """1 if cell (ix, iy) is inside the grid and NODATA (a wall where walls are on)."""
    cells = ti.static(pm.cell)
    w = 0
    if 0 <= ix < cells.shape[1] and 0 <= iy < cells.shape[0]:
        w = ti.select(cells[iy, ix] == CELL_OUT, 1, 0)
    return w


@ti.func
def cell_code(x: vec3, pm: ti.template(), terrain: ti.template()) -> ti.i32:
    """The code of the cell under x (CELL_OUT outside the extent); CELL_OK on the plane."""
    code = CELL_OK
    if ti.static(terrain):
        if pm.switch[S.TERRAIN] != 0:
            c = _cell_of(x, pm)
            cells = ti.static(pm.cell)
            code = CELL_OUT
            if 0 <= c[0] < cells.shape[1] and 0 <= c[1] < cells.shape[0]:
                code = cells[c[1], c[0]]
    return code


@ti.func
def base_frame(i: ti.i32, x: vec3, r: ti.f64, v: vec3, known: ti.template(), step: ti.i64,
               st: ti.template(), pm: ti.template(), terrain: ti.template()) -> vec4:
    """(n, h) of the base under particle i (radius r) at x (:func:`surface`); on a terrain
    also the cell code, kept in ``st.bstate[i]`` (code + 1, B_SEEN + code, or B_LEFT).

    A particle found out of the domain for the first time gets B_LEFT and a neighbour
    rebuild is requested after ``step`` (the rebuild drops it from every list).  The frame of
    a particle whose position has not changed since it was computed is read back from
    ``st.gcache`` (a resting particle keeps its position; :func:`settle` stores the frame of
    a particle that comes to rest and drops that of one that moves); the value is the same,
    only the lookup is saved.

    The normal is not computed for a particle that cannot touch the base, (z - z_b) n_min >
    R + gap with n_min the smallest n_z of the grid (``P.TNMIN``), and does not take the rest
    test (with ``known``, the velocity ``v`` of the rest test is given: |v| >= v_d or the test
    is off; without, the caller decides later): (0, 0, 0, z - z_b) is returned, n_z = 0
    marking "no normal" (no spring, no friction, no rest test reads it: h = z - z_b >= the
    true distance > R + gap); :func:`full_frame` computes it where a later rest test needs it.
    """
    geo = vec4(0.0, 0.0, 1.0, x[2])
    if ti.static(terrain):
        if pm.switch[S.TERRAIN] != 0:
            b = st.bstate[i]
            if b == B_OK or b == B_WALL:
                geo = st.gcache[i]
            elif b != B_LEFT:
                uv = _grid_uv(x, pm)
                cells = ti.static(pm.cell)
                ix = ti.floor(uv[0] + 0.5, ti.i32)
                iy = ti.floor(uv[1] + 0.5, ti.i32)
                code = CELL_OUT
                if 0 <= ix < cells.shape[1] and 0 <= iy < cells.shape[0]:
                    code = cells[iy, ix]
                if code == CELL_OUT:
                    st.bstate[i] = B_LEFT
                    ti.atomic_min(st.flags[F_REBUILD], step)
                else:
                    ptc = _patch(uv[0], uv[1], pm)
                    dz = x[2] - ptc[2]
                    slow = 0
                    if ti.static(known):  # (the condition of dem.physics.at_rest)
                        slow = ti.select(
                            pm.switch[S.TRIG] != 0 and v.norm() < pm.real[P.VD], 1, 0)
                    if slow == 0 and dz * pm.real[P.TNMIN] > r + pm.real[P.GAP]:
                        geo = vec4(0.0, 0.0, 0.0, dz)
                    else:
                        geo = _normal_frame(ptc, x[2], pm)
                    st.bstate[i] = B_SEEN + code  # :func:`settle` keeps the frame if it rests
    return geo


@ti.func
def full_frame(geo: vec4, x: vec3, pm: ti.template(), terrain: ti.template()) -> vec4:
    """``geo`` with its normal: computed at x where :func:`base_frame` skipped it (never on
    the plane)."""
    out = geo
    if ti.static(terrain):
        if geo[2] == 0.0:
            out = surface(x, pm, terrain)
    return out


@ti.func
def base_code(i: ti.i32, st: ti.template(), pm: ti.template(), terrain: ti.template()) -> ti.i32:
    """The cell code :func:`base_frame` found for particle i (CELL_OUT: it left the domain);
    CELL_OK on the plane."""
    code = CELL_OK
    if ti.static(terrain):
        if pm.switch[S.TERRAIN] != 0:
            b = st.bstate[i]
            code = ti.select(b >= B_SEEN, b - B_SEEN, b - 1)
    return code


@ti.func
def settle(i: ti.i32, geo: vec4, mob: ti.i32, st: ti.template(), pm: ti.template(),
           terrain: ti.template()):
    """After the rest test of particle i: a resting particle (``mob`` = 0) keeps its position,
    so its frame ``geo`` is stored for the next evaluation (B_OK / B_WALL); a moving one's
    stored frame is dropped (B_SEEN + code)."""
    if ti.static(terrain):
        if pm.switch[S.TERRAIN] != 0:
            b = st.bstate[i]
            if mob == 0:
                if b >= B_SEEN and geo[2] > 0.0:
                    st.gcache[i] = geo
                    st.bstate[i] = b - B_SEEN + 1
            elif b == B_OK or b == B_WALL:
                st.bstate[i] = B_SEEN + b - 1


@ti.func
def nodata_walls(x: vec3, r: ti.f64, pm: ti.template()) -> vec3:
    """Linear springs k_w * penetration from the vertical walls of the NODATA cells among the
    8 neighbours of x's cell: a face neighbour's facing edge (a plane), a diagonal
    neighbour's corner (a point, only where neither adjacent face neighbour is a wall, so a
    straight or concave wall pushes once).  Horizontal forces; needs R <= cellsize."""
    f = vec3(0.0)
    c = _cell_of(x, pm)
    ix = c[0]
    iy = c[1]
    h = 1.0 / pm.real[P.TINV]
    kw = pm.real[P.KW]
    xl = pm.real[P.TX0] + (ix - 0.5) * h  # the cell's edges
    xr = xl + h
    yl = pm.real[P.TY0] + (iy - 0.5) * h
    yr = yl + h
    we = _wall(ix + 1, iy, pm)
    ww = _wall(ix - 1, iy, pm)
    wn = _wall(ix, iy + 1, pm)
    ws = _wall(ix, iy - 1, pm)
    if we == 1:
        f[0] -= kw * ti.max(x[0] + r - xr, 0.0)
    if ww == 1:
        f[0] += kw * ti.max(xl - (x[0] - r), 0.0)
    if wn == 1:
        f[1] -= kw * ti.max(x[1] + r - yr, 0.0)
    if ws == 1:
        f[1] += kw * ti.max(yl - (x[1] - r), 0.0)
    for k in ti.static(range(4)):
        sx = ti.static(1 if k % 2 == 0 else -1)
        sy = ti.static(1 if k < 2 else -1)
        face_x = we
        face_y = wn
        cx = xr
        cy = yr
        if ti.static(sx == -1):
            face_x = ww
            cx = xl
        if ti.static(sy == -1):
            face_y = ws
            cy = yl
        if face_x == 0 and face_y == 0 and _wall(ix + sx, iy + sy, pm) == 1:
            dx = x[0] - cx
            dy = x[1] - cy
            d = ti.sqrt(dx * dx + dy * dy)
            if 0.0 < d < r:
                f[0] += kw * (r - d) * dx / d
                f[1] += kw * (r - d) * dy / d
    return f
