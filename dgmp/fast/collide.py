"""Compiled core of the collision checker: one loop per configuration over the sphere groups.

:class:`dgmp.world.collision.Checker` answers for a batch of configurations with NumPy steps over
its sphere groups and their tests (about 25 group tests, each a dozen array operations), so a
small call costs the same fixed overhead whatever its size. Here the same bounds are
computed by one compiled loop per configuration, from flat tables built once per checker
(:func:`pack`): the primitives, the distance grids and the groups with their tests. The link
frames are compiled too (:func:`link_frames`, the operations of ``Checker._poses``).

The formulas are those of :mod:`dgmp.world.collision` (``Primitive.sd`` and ``bound``,
``DistanceGrid.bound`` and ``exact``, ``_Test.coarse`` and ``fine``, the hip table);
``tests/test_collision.py`` compares both to rounding.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit, prange


HALFSPACE, SPHERE, CAPSULE, BOX, CYLINDER, REVOLVED, HULL = range(7)
KINDS = {"halfspace": HALFSPACE, "sphere": SPHERE, "capsule": CAPSULE, "box": BOX,
         "cylinder": CYLINDER, "revolved": REVOLVED, "hull": HULL}
FRAMES = ("world", "torso", "RBicep")
LINKS = ("RBicep", "RForeArm", "r_wrist", "tool")

# columns of the primitive table (one row of floats per primitive)
_C, _ROT, _RAD, _HALF, _A, _B, _Z, _HH, _PAD, _BSC, _BSR, _HASBS, _HASROT, _KIND, _G0, _G1 = (
    0, 3, 12, 13, 16, 19, 22, 23, 24, 25, 28, 29, 30, 31, 32, 33)
_NPAR = 34
# columns of the grid table: values offset, strides (3), top index (3), lo (3), step, exact
# primitives (first, end) in the grid-primitive list
_GOFF, _GSTR, _GTOP, _GLO, _GSTEP, _GP0, _GP1 = 0, 1, 4, 7, 10, 11, 12
_NGRID = 13


def _prim_row(prim, geo: list, offset: int) -> np.ndarray:
    """A primitive's row; its profile (r, z pairs) or hull planes (n, offset) go to ``geo``,
    where they start at ``offset``. Kept on the primitive (``_row``) for the next checker that
    shares it (the robot's own primitives)."""
    cached = prim.__dict__.get("_row")
    if cached is None:
        cached = prim._row = _prim_row_and_geometry(prim)
    row, extra = cached
    row = row.copy()
    row[_G0], row[_G1] = offset, offset + len(extra)
    geo.append(extra)
    return row


def _prim_row_and_geometry(prim) -> tuple[np.ndarray, np.ndarray]:
    """A primitive's row (without its geometry's offsets) and its geometry, flat."""
    row = np.zeros(_NPAR)
    p = prim.p
    centre = p.get("center", p.get("origin"))
    if centre is not None:
        row[_C:_C + 3] = centre
    rot = p.get("rot")
    row[_ROT:_ROT + 9] = (np.eye(3) if rot is None else rot).ravel()
    row[_HASROT] = rot is not None
    row[_RAD] = float(p.get("radius", 0.0))
    if "half" in p:
        row[_HALF:_HALF + 3] = p["half"]
    if "a" in p:
        row[_A:_A + 3], row[_B:_B + 3] = p["a"], p["b"]
    row[_Z] = float(p.get("z", 0.0))
    row[_HH] = float(p.get("half_height", 0.0))
    row[_PAD] = prim.pad
    if prim.bsphere is not None:
        row[_BSC:_BSC + 3], row[_BSR], row[_HASBS] = prim.bsphere[0], prim.bsphere[1], 1.0
    row[_KIND] = KINDS[prim.kind]
    extra = (p["profile"].ravel() if prim.kind == "revolved" else
             np.c_[p["normals"], p["offsets"]].ravel() if prim.kind == "hull" else np.zeros(0))
    return row, np.asarray(extra, dtype=float)


def pack(checker) -> tuple:
    """Flat tables of a checker's groups, tests, grids and primitives: the arguments of
    :func:`bounds` after ``threshold`` and ``stop_at_hit``'s torso table."""
    prims, index = [], {}

    def prim_ids(plist):
        out = []
        for p in plist:
            if id(p) not in index:
                index[id(p)] = len(prims)
                prims.append(p)
            out.append(index[id(p)])
        return out

    grids, grid_index = [], {}
    test_rows, test_prims = [], []     # (frame, grid or -1, first, end) of a prim-id list
    g_rows, g_centres, g_radii, g_mid = [], [], [], []
    for grp in checker.groups:
        first_test = len(test_rows)
        for t in grp["tests"]:
            lo = len(test_prims)
            gid = -1
            if t.grid is not None:
                gid = grid_index.setdefault(id(t.grid), len(grids))
                if gid == len(grids):
                    grids.append(t.grid)
            else:
                test_prims.extend(prim_ids(t.prims))
            test_rows.append((FRAMES.index(t.frame), gid, lo, len(test_prims)))
        s0 = sum(len(c) for c in g_centres)
        g_centres.append(grp["centers"])
        g_radii.append(grp["radii"])
        g_rows.append((LINKS.index(grp["link"]), first_test, len(test_rows), s0,
                       s0 + len(grp["centers"])))
        g_mid.append((*grp["mid"], grp["rad"]))
    gtab, grid_prims, offset = [], [], 0
    for g in grids:
        lo = len(grid_prims)
        grid_prims.extend(prim_ids(g.prims))
        gtab.append((offset, *g._strides, *g._hi_index, *g.lo, g.step, lo, len(grid_prims)))
        offset += len(g.values)
    par, geo = pack_prims(prims)
    return (np.asarray(g_rows, np.int64).reshape(-1, 5), np.asarray(g_mid, float).reshape(-1, 4),
            np.vstack(g_centres).astype(float), np.concatenate(g_radii).astype(float),
            np.asarray(test_rows, np.int64).reshape(-1, 4), np.asarray(test_prims, np.int64),
            _grid_values(tuple(grids)),
            np.asarray(gtab, float).reshape(-1, _NGRID), np.asarray(grid_prims, np.int64),
            par, geo)


# The helpers take a point as three floats and at most two arrays: numba reference-counts
# every array a function handles, and with a dozen array arguments that cost 100 ns a call.

@njit(cache=True, nogil=True, inline="always")
def _local(x, y, z, par, i):  # pragma: no cover (compiled)
    """(x, y, z) in primitive i's frame (centre, axes = columns of rot)."""
    x, y, z = x - par[i, _C], y - par[i, _C + 1], z - par[i, _C + 2]
    if par[i, _HASROT] == 0.0:
        return x, y, z
    r = _ROT
    return (x * par[i, r + 0] + y * par[i, r + 3] + z * par[i, r + 6],
            x * par[i, r + 1] + y * par[i, r + 4] + z * par[i, r + 7],
            x * par[i, r + 2] + y * par[i, r + 5] + z * par[i, r + 8])


@njit(cache=True, nogil=True, inline="always")
def profile_sd(rm, zm, geo, lo, hi):  # pragma: no cover (compiled)
    """Signed distance of a 2-D point (rm >= 0, zm) to the closed profile polygon of a solid of
    revolution stored as (r, z) pairs in geo[lo:hi]: distance to the nearest edge, inside by
    the crossing number of a ray toward +r. Edges on the axis (r = 0 at both ends) count for
    the inside test only (they are not surfaces of the solid)."""
    best, inside = np.inf, False
    for a in range(lo, hi, 2):
        b = a + 2 if a + 2 < hi else lo
        ar, az, br, bz = geo[a], geo[a + 1], geo[b], geo[b + 1]
        er, ez = br - ar, bz - az
        if ar != 0.0 or br != 0.0:
            wr, wz = rm - ar, zm - az
            t = min(max((wr * er + wz * ez) / (er * er + ez * ez), 0.0), 1.0)
            dr, dz = wr - t * er, wz - t * ez
            best = min(best, dr * dr + dz * dz)
        if ez != 0.0 and ((az <= zm) != (bz <= zm)) and rm < ar + (zm - az) * er / ez:
            inside = not inside
    return -np.sqrt(best) if inside else np.sqrt(best)


@njit(cache=True, nogil=True, inline="always")
def _sd(i, px, py, pz, par, geo):  # pragma: no cover (compiled)
    """Primitive.sd: signed distance of a point to primitive i, pad included."""
    k = int(par[i, _KIND])
    if k == HALFSPACE:
        d = pz - par[i, _Z]
    elif k == SPHERE:
        x, y, z = px - par[i, _C], py - par[i, _C + 1], pz - par[i, _C + 2]
        d = np.sqrt(x * x + y * y + z * z) - par[i, _RAD]
    elif k == CAPSULE:
        abx, aby, abz = par[i, _B] - par[i, _A], par[i, _B + 1] - par[i, _A + 1], par[i, _B + 2] - par[i, _A + 2]
        ax, ay, az = px - par[i, _A], py - par[i, _A + 1], pz - par[i, _A + 2]
        t = (ax * abx + ay * aby + az * abz) / (abx * abx + aby * aby + abz * abz)
        t = min(max(t, 0.0), 1.0)
        x, y, z = ax - t * abx, ay - t * aby, az - t * abz
        d = np.sqrt(x * x + y * y + z * z) - par[i, _RAD]
    elif k == BOX:
        x, y, z = _local(px, py, pz, par, i)
        ex, ey, ez = abs(x) - par[i, _HALF], abs(y) - par[i, _HALF + 1], abs(z) - par[i, _HALF + 2]
        ox, oy, oz = max(ex, 0.0), max(ey, 0.0), max(ez, 0.0)
        d = np.sqrt(ox * ox + oy * oy + oz * oz) + min(max(max(ex, ey), ez), 0.0)
    elif k == CYLINDER:
        x, y, z = _local(px, py, pz, par, i)
        qx, qy = np.sqrt(x * x + y * y) - par[i, _RAD], abs(z) - par[i, _HH]
        ox, oy = max(qx, 0.0), max(qy, 0.0)
        d = np.sqrt(ox * ox + oy * oy) + min(max(qx, qy), 0.0)
    elif k == REVOLVED:
        x, y, z = _local(px, py, pz, par, i)
        d = profile_sd(np.sqrt(x * x + y * y), z, geo, int(par[i, _G0]), int(par[i, _G1]))
    else:  # HULL: planes (n, offset)
        d = -np.inf
        for f in range(int(par[i, _G0]), int(par[i, _G1]), 4):
            d = max(d, px * geo[f] + py * geo[f + 1] + pz * geo[f + 2] - geo[f + 3])
    return d - par[i, _PAD] if par[i, _PAD] != 0.0 else d


@njit(cache=True, nogil=True, inline="always")
def _bsphere_sd(i, px, py, pz, par):  # pragma: no cover (compiled)
    """Signed distance to primitive i's bounding sphere, pad included: a lower bound of its sd."""
    x, y, z = px - par[i, _BSC], py - par[i, _BSC + 1], pz - par[i, _BSC + 2]
    return np.sqrt(x * x + y * y + z * z) - par[i, _BSR] - par[i, _PAD]


@njit(cache=True, nogil=True, inline="always")
def _bound(i, px, py, pz, par, geo):  # pragma: no cover (compiled)
    """Primitive.bound: the bounding-sphere distance, exact within 5 cm of it."""
    if par[i, _HASBS] == 0.0:
        return _sd(i, px, py, pz, par, geo)
    outer = _bsphere_sd(i, px, py, pz, par)
    if outer < 0.05:
        return _sd(i, px, py, pz, par, geo)
    return outer


@njit(cache=True, nogil=True, inline="always")
def _grid_bound(g, px, py, pz, gtab, values):  # pragma: no cover (compiled)
    """DistanceGrid.bound: the nearest node's value minus the distance to it."""
    step = gtab[g, _GSTEP]
    flat = int(gtab[g, _GOFF])
    dd = 0.0
    for a in range(3):
        f = ((px if a == 0 else py if a == 1 else pz) - gtab[g, _GLO + a]) / step
        i = min(max(np.rint(f), 0.0), gtab[g, _GTOP + a])
        d = (f - i) * step
        dd += d * d
        flat += int(i) * int(gtab[g, _GSTR + a])
    return float(values[flat]) - np.sqrt(dd)


@njit(cache=True, nogil=True)
def link_frames(cos, sin, parent, origin, joint, plane, mount, links, frames):  # pragma: no cover (compiled)
    """The link frames :func:`bounds` reads, as ``Checker._poses`` computes them.

    Parameters
    ----------
    cos, sin : ndarray, shape (N, 6)
        Of the joint angles (NumPy's, so that the frames equal ``Checker._poses``'s bitwise).
    parent, origin, joint, plane, mount, links, frames
        :func:`dgmp.world.collision.frame_tables`.

    Returns
    -------
    ndarray, shape (N, 12, 12)
        Slot ``3 link + frame`` (:data:`LINKS`, :data:`FRAMES`): the link's frame in that frame,
        column j of its rotation at 3 j .. 3 j + 2, then the origin; the slots of ``RBicep``
        for links other than the tool are zero. Same operations in the same order as
        :func:`dgmp.world.robot.chain_columns` and ``Checker._poses``.
    """
    N, L = cos.shape[0], parent.shape[0]
    out = np.zeros((N, 12, 12))
    W = np.empty((L, 12))                     # world frames: columns (9), origin (3)
    for n in range(N):
        for l in range(L):
            pa = parent[l]
            if pa < 0:
                for m in range(12):
                    W[l, m] = 0.0
                W[l, 0] = W[l, 4] = W[l, 8] = 1.0
            else:
                for m in range(12):
                    W[l, m] = W[pa, m]
            if origin[l, 0] != 0.0 or origin[l, 1] != 0.0 or origin[l, 2] != 0.0:
                for a in range(3):
                    acc = 0.0
                    for j in range(3):
                        if origin[l, j] != 0.0:
                            acc = acc + W[l, 3 * j + a] * origin[l, j]
                    W[l, 9 + a] = W[l, 9 + a] + acc
            jt = joint[l]
            if jt >= 0:
                i, k = plane[l, 0], plane[l, 1]
                c, s = cos[n, jt], sin[n, jt]
                for a in range(3):
                    ci, ck = W[l, 3 * i + a], W[l, 3 * k + a]
                    W[l, 3 * i + a] = ci * c + ck * s
                    W[l, 3 * k + a] = ck * c - ci * s
        t = L - 1                             # the tool: its mount rotation
        for a in range(3):
            c0, c1, c2 = W[t, a], W[t, 3 + a], W[t, 6 + a]
            for j in range(3):
                W[t, 3 * j + a] = c0 * mount[0, j] + c1 * mount[1, j] + c2 * mount[2, j]
        for li in range(links.shape[0]):
            lk = links[li]
            for fi in range(frames.shape[0]):
                if fi == 2 and li != links.shape[0] - 1:
                    continue                  # the RBicep frame only for the tool
                sl = 3 * li + fi
                f = frames[fi]
                if f < 0:
                    for m in range(12):
                        out[n, sl, m] = W[lk, m]
                    continue
                for j in range(3):            # Crel[j][i] = C_f[i] . C[j]
                    for i in range(3):
                        out[n, sl, 3 * j + i] = (W[f, 3 * i] * W[lk, 3 * j] + W[f, 3 * i + 1] * W[lk, 3 * j + 1]
                                                 + W[f, 3 * i + 2] * W[lk, 3 * j + 2])
                for i in range(3):
                    out[n, sl, 9 + i] = (W[f, 3 * i] * (W[lk, 9] - W[f, 9])
                                         + W[f, 3 * i + 1] * (W[lk, 10] - W[f, 10])
                                         + W[f, 3 * i + 2] * (W[lk, 11] - W[f, 11]))
    return out


@njit(cache=True, nogil=True, parallel=True)
def bounds(poses, q0, threshold, stop_at_hit, hip_table, hip_lo, hip_step, hip_speed,
           groups, group_mid, centres, radii, tests, test_prims, values, gtab, grid_prims,
           par, geo):  # pragma: no cover (compiled)
    """Lower bounds (N,) of the smallest counted distance, as ``Checker._bounds_numpy``.

    Parameters
    ----------
    poses : ndarray, shape (N, 12, 12)
        Per configuration, slot ``3 link + frame`` (links :data:`LINKS`, frames
        :data:`FRAMES`): the link's frame in that frame, column j of its rotation at
        3 j .. 3 j + 2, then the origin.
    q0 : ndarray, shape (N,)
        Hip angles, radians (the torso table).
    threshold : float
        Bounds are refined below it, metres.
    stop_at_hit : bool
        Stop a configuration at its first bound below ``threshold`` (the collision test:
        its value is then only known to be below ``threshold``).
    hip_table, hip_lo, hip_step, hip_speed
        The torso's clearance table over the hip angle.
    groups, ..., geo
        The tables of :func:`pack`.
    """
    N = poses.shape[0]
    out = np.empty(N)
    nhip = hip_table.shape[0]
    for n in prange(N):                       # configurations on numba's threads
        f = (q0[n] - hip_lo) / hip_step
        k = int(min(max(np.rint(f), 0.0), nhip - 1.0))
        best = hip_table[k] - hip_speed * abs(f - k) * hip_step
        hit = stop_at_hit and best < threshold
        gi = 0
        while gi < groups.shape[0] and not hit:
            link, t0, t1, s0, s1 = groups[gi, 0], groups[gi, 1], groups[gi, 2], groups[gi, 3], groups[gi, 4]
            mx, my, mz, rad = group_mid[gi, 0], group_mid[gi, 1], group_mid[gi, 2], group_mid[gi, 3]
            for ti in range(t0, t1):
                frame, grid, p0, p1 = tests[ti, 0], tests[ti, 1], tests[ti, 2], tests[ti, 3]
                sl = 3 * link + frame
                cx = poses[n, sl, 9] + poses[n, sl, 0] * mx + poses[n, sl, 3] * my + poses[n, sl, 6] * mz
                cy = poses[n, sl, 10] + poses[n, sl, 1] * mx + poses[n, sl, 4] * my + poses[n, sl, 7] * mz
                cz = poses[n, sl, 11] + poses[n, sl, 2] * mx + poses[n, sl, 5] * my + poses[n, sl, 8] * mz
                if grid >= 0:
                    coarse = _grid_bound(grid, cx, cy, cz, gtab, values)
                else:
                    coarse = np.inf
                    for j in range(p0, p1):
                        coarse = min(coarse, _bound(test_prims[j], cx, cy, cz, par, geo))
                coarse -= rad
                if coarse >= threshold:
                    best = min(best, coarse)
                    continue
                d = np.inf
                for s in range(s0, s1):
                    a, b, c = centres[s, 0], centres[s, 1], centres[s, 2]
                    x = poses[n, sl, 0] * a + poses[n, sl, 3] * b + poses[n, sl, 6] * c + poses[n, sl, 9]
                    y = poses[n, sl, 1] * a + poses[n, sl, 4] * b + poses[n, sl, 7] * c + poses[n, sl, 10]
                    z = poses[n, sl, 2] * a + poses[n, sl, 5] * b + poses[n, sl, 8] * c + poses[n, sl, 11]
                    if grid >= 0:
                        ds = _grid_bound(grid, x, y, z, gtab, values) - radii[s]
                        if ds < threshold:
                            e = np.inf
                            for j in range(int(gtab[grid, _GP0]), int(gtab[grid, _GP1])):
                                e = min(e, _sd(grid_prims[j], x, y, z, par, geo))
                            ds = e - radii[s]
                    else:
                        e = np.inf
                        for j in range(p0, p1):
                            e = min(e, _sd(test_prims[j], x, y, z, par, geo))
                        ds = e - radii[s]
                    d = min(d, ds)
                best = min(best, d)
                if stop_at_hit and d < threshold:
                    hit = True
                    break
            gi += 1
        out[n] = best
    return out


def pack_prims(prims: list) -> tuple[np.ndarray, np.ndarray]:
    """The primitive table and geometry (``par``, ``geo``) of a list of primitives, in order."""
    geo, rows, offset = [], [], 0
    for p in prims:
        rows.append(_prim_row(p, geo, offset))
        offset += len(geo[-1])
    par = np.vstack(rows) if rows else np.zeros((0, _NPAR))
    return par, np.concatenate(geo + [np.zeros(0)]).astype(float)


@functools.lru_cache(maxsize=8)
def _grid_values(grids: tuple) -> np.ndarray:
    """The values of distance grids one after another (a few million floats: copied once for
    the cached grids that checkers share)."""
    out = np.concatenate([g.values for g in grids]) if grids else np.zeros(0, np.float32)
    out.setflags(write=False)
    return out


@njit(cache=True, nogil=True, parallel=True)
def sphere_clearance(centres, radii, par, geo, start):  # pragma: no cover (compiled)
    """Smallest signed distance of each row's spheres to the primitives: the checker's hip table.

    min over spheres s and primitives i of ``sd_i(centre_s) - radius_s``, ``Primitive.sd``
    (pad included), and ``start``. A primitive with a bounding sphere (revolved shapes) is
    measured exactly only where the distance to that sphere, a lower bound, is below the
    row's current minimum: the minimum is the same.

    Parameters
    ----------
    centres : ndarray, shape (H, S, 3)
        Sphere centres of each row, in the primitives' frame, metres.
    radii : ndarray, shape (S,)
    par, geo
        :func:`pack_prims`.
    start : ndarray, shape (H,)
        A clearance already known (of other primitives; +inf for none), metres.

    Returns
    -------
    ndarray, shape (H,)
        Metres.
    """
    H, S = centres.shape[0], centres.shape[1]
    out = np.empty(H)
    for h in prange(H):
        best = start[h]
        for s in range(S):
            px, py, pz, r = centres[h, s, 0], centres[h, s, 1], centres[h, s, 2], radii[s]
            for i in range(par.shape[0]):
                if par[i, _HASBS] != 0.0 and _bsphere_sd(i, px, py, pz, par) - r >= best:
                    continue
                best = min(best, _sd(i, px, py, pz, par, geo) - r)
        out[h] = best
    return out
