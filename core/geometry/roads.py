"""Road network known to the tracker, tabulated for road-constrained tracking.

A road-constrained track has the state ``(s, s_dot)``: arc length along its road (m) and speed
along it (m/s). The road geometry gives the ground point ``X(s)`` (ECEF, terrain included) and
its derivatives, so a track follows bends exactly and only speed changes are manoeuvres.

Each road is tabulated once every ``ds_m`` metres (default 2 m) with ``X``, ``dX/ds`` and
``d2X/ds2`` in ECEF, ``(e, n)`` and the unit tangent in the region frame, and ``dX/dn``, the
ECEF derivative of the ground point across the road (for the road-map error's share of R,
``kernels.road_predict``); between samples the table is interpolated linearly. With bends
of radius >= 50 m and 90 m terrain posts the interpolation error is about 1 cm at most (chord
error ds^2 / (8 radius), plus the terrain's share); see tests/geometry/test_roads.py.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from core.geometry.ground_frame import GroundFrame
from core.geometry.targets import RoadPath
from core.kernels.bundles import ROW_D2X, ROW_DX, ROW_EN, ROW_TANGENT, ROW_X, RoadArrays

CHI2_2DOF_999 = 13.815510557964274
"""The 99.9 % quantile of the chi-square distribution with 2 degrees of freedom, -2 ln(0.001)."""
MAX_SEARCH_M = 5000.0
"""The farthest a road sample is searched from a point (``RoadTable.nearest_samples``)."""
COARSE_STRIDE = 8
"""Every how many road samples the Mahalanobis search first looks (``RoadTable.nearest_samples``):
16 m at 2 m samples, under the narrow axis of a report's 99.9 % ellipse (3.7 x 6 m range sigma)."""


@dataclass(frozen=True)
class RoadTable:
    """Tabulated roads, concatenated. N samples in all, W roads.

    Attributes
    ----------
    ds_m : sample spacing
    offset : (W,) index of each road's first sample; count : (W,) samples per road
    length_m : (W,)
    X : (N, 3) ECEF ground point; dX : (N, 3) dX/ds; d2X : (N, 3) d2X/ds2
    en : (N, 2) region-frame point; tangent_en : (N, 2) unit tangent in the region frame
    dX_dn : (N, 3) dX/dn = J n, the ground point's derivative along the unit left normal
        n = (-t_n, t_e) of the road (J = d(ECEF)/d(e, n) of the terrain point, slope included)
    """

    ds_m: float
    offset: np.ndarray
    count: np.ndarray
    length_m: np.ndarray
    X: np.ndarray
    dX: np.ndarray
    d2X: np.ndarray
    en: np.ndarray
    tangent_en: np.ndarray
    dX_dn: np.ndarray

    def _index(self, road, s):
        s = np.clip(s, 0.0, self.length_m[road])
        u = s / self.ds_m
        i = np.minimum(np.floor(u).astype(np.int64), self.count[road] - 2)
        f = u - i
        return self.offset[road] + i, f[..., None]

    def evaluate(self, road, s):
        """Ground point and derivatives at arc lengths s (clipped to the road).

        road : (...) int road index; s : (...) arc length (m), broadcast together.
        Returns X (..., 3), dX (..., 3), d2X (..., 3), en (..., 2), tangent_en (..., 2).
        """
        g, f = self._index(road, s)
        a = self.stacked[g]
        v = a + f * (self.stacked[g + 1] - a)
        return (v[..., ROW_X:ROW_X + 3], v[..., ROW_DX:ROW_DX + 3], v[..., ROW_D2X:ROW_D2X + 3],
                v[..., ROW_EN:ROW_EN + 2], v[..., ROW_TANGENT:ROW_TANGENT + 2])

    def lateral(self, road, s):
        """dX/dn (..., 3) at arc lengths s (clipped to the road), interpolated as ``evaluate``."""
        g, f = self._index(road, s)
        return self.dX_dn[g] + f * (self.dX_dn[g + 1] - self.dX_dn[g])

    @property
    def stacked(self) -> np.ndarray:
        """(N, 16) columns X, dX, d2X, en, tangent_en, dX_dn: one gather serves them all. The
        first ROW_WIDTH (13) are a track's row (``bundles.RoadCombined.row``, ``kernels._road_lerp``)."""
        st = self.__dict__.get("_st")
        if st is None:
            st = np.concatenate([self.X, self.dX, self.d2X, self.en, self.tangent_en, self.dX_dn], axis=1)
            object.__setattr__(self, "_st", st)
        return st

    def en_at(self, road, s):
        g, f = self._index(road, s)
        return self.en[g] + f * (self.en[g + 1] - self.en[g])

    def project(self, road, en, P=None):
        """Arc length of the road sample nearest to each point. road (M,), en (M, 2) -> (M,).

        With P (M, 2, 2), the point's covariance, "nearest" is in its Mahalanobis distance
        (``nearest_samples``): a report located 400 m off across the line of sight lies nearer,
        in metres, to the next leg of a road that turns than to its own spot on the road."""
        out = np.empty(road.shape[0])
        for w in np.unique(road):  # loop over the few distinct roads of the new tracks
            sel = road == w
            out[sel] = self.nearest_samples(int(w), en[sel], None if P is None else P[sel]) * self.ds_m
        return out

    def nearest_samples(self, w: int, en, P=None, lam=None, Pinv=None) -> np.ndarray:
        """Index (within road w) of the sample nearest to each point en (n, 2): in metres, or
        with P (n, 2, 2) in the Mahalanobis distance (x - en)' P^-1 (x - en). lam (n,) and Pinv
        (n, 2, 2): P's larger eigenvalues and inverses where the caller has them (the tracker's
        closed forms, ``initiation.report_covariances``); default LAPACK's.

        With P, vectorised over the points: every ``COARSE_STRIDE``-th sample inside the
        point's 99.9 % ellipse (at most ``MAX_SEARCH_M`` away) and the nearest in metres are the
        candidates; the best of them is refined among the samples within one stride of it. The
        Mahalanobis distance along a road leg is smooth with its minimum at the leg's nearest
        point to the ellipse's centre line, so the refinement finds the minimum on the leg the
        coarse search picked."""
        lo, count = int(self.offset[w]), int(self.count[w])
        nearest, dist = nearest_sample(self.en[lo:lo + count], *self._blocks(w), COARSE_STRIDE,
                                       np.ascontiguousarray(np.reshape(en, (-1, 2)), dtype=float))
        if P is None or nearest.size == 0:
            return nearest
        lam = np.linalg.eigvalsh(P)[:, -1] if lam is None else lam
        radius = np.minimum(np.sqrt(CHI2_2DOF_999 * lam), MAX_SEARCH_M)
        near = dist <= radius  # elsewhere no sample lies in the ellipse: the nearest in metres stands
        if not near.any():
            return nearest
        out = nearest.copy()
        Pinv = np.linalg.inv(P[near]) if Pinv is None else Pinv[near]
        out[near] = self._mahalanobis_nearest(w, en[near], Pinv, nearest[near], radius[near])
        return out

    def _mahalanobis_nearest(self, w, en, Pinv, nearest, radius) -> np.ndarray:
        """``nearest_samples`` with P's inverse Pinv for points that have road samples inside
        their ellipse (compiled: ``mahalanobis_nearest``)."""
        lo, count = int(self.offset[w]), int(self.count[w])
        return mahalanobis_nearest(self.en[lo:lo + count], np.ascontiguousarray(en), np.ascontiguousarray(Pinv),
                                   nearest.astype(np.int64), radius, COARSE_STRIDE)

    @property
    def kernel_arrays(self) -> RoadArrays:
        """The table as the compiled steps take it (``kernels.bundles.RoadArrays``)."""
        return RoadArrays(self.stacked, self.offset, self.count, self.length_m, self.ds_m)

    def _blocks(self, w):
        """Road w's samples in blocks of ``COARSE_STRIDE`` and superblocks of ``COARSE_STRIDE``
        blocks: each one's middle sample and the farthest any of its samples lies from that one (m)
        (built once; ``nearest_sample``). Returns (centre (nb, 2), reach (nb,), super_centre (ns, 2),
        super_reach (ns,)): the middle samples' (e, n) (m), copied out of the table so that a search
        reads them in order (a road's superblock middles lie 64 samples apart in the table: gathered
        from it, every one is another cache line; on the 200-road dense grid that made the initiation's
        road search memory-bound)."""
        blocks = self.__dict__.setdefault("_blocks_of", {})
        if w not in blocks:
            lo, count = int(self.offset[w]), int(self.count[w])
            en = self.en[lo:lo + count]
            out = []
            for size in (COARSE_STRIDE, COARSE_STRIDE * COARSE_STRIDE):  # blocks, superblocks
                start = np.arange(0, count, size)
                centre = np.minimum(start + size // 2, count - 1)
                idx = np.minimum(start[:, None] + np.arange(size), count - 1)
                out += [np.ascontiguousarray(en[centre], dtype=float),
                        np.linalg.norm(en[idx] - en[centre][:, None], axis=-1).max(axis=1)]
            blocks[w] = tuple(out)
        return blocks[w]

    @property
    def block_arrays(self):
        """Every road's ``_blocks``, concatenated for the compiled searches of many roads at once
        (``tracking.initiation``): (block_offset (W + 1,), centre, reach, super_offset (W + 1,),
        super_centre, super_reach); road w's blocks are ``block_offset[w]:block_offset[w + 1]``,
        their centres (e, n) (m) (built once)."""
        out = self.__dict__.get("_block_arrays")
        if out is None:
            W = self.count.size
            parts = [self._blocks(w) for w in range(W)]
            out = []
            for k in (0, 2):  # blocks, superblocks
                off = np.zeros(W + 1, np.int64)
                off[1:] = np.cumsum([p[k].shape[0] for p in parts])
                out += [off, np.concatenate([p[k] for p in parts] + [np.zeros((0, 2))]).astype(float),
                        np.concatenate([p[k + 1] for p in parts] + [np.zeros(0)]).astype(float)]
            out = tuple(out)
            object.__setattr__(self, "_block_arrays", out)
        return out

    def tree(self, w):
        """k-d tree of road w's samples (built once; the tests' reference for ``nearest_sample``)."""
        from scipy.spatial import cKDTree

        trees = self.__dict__.setdefault("_trees", {})
        if w not in trees:
            trees[w] = cKDTree(self.en[self.offset[w]:self.offset[w] + self.count[w]])
        return trees[w]


def tabulate_roads(paths: tuple[RoadPath, ...], frame: GroundFrame, ds_m: float = 2.0) -> RoadTable:
    """Tabulate road paths on the terrain of a ground frame."""
    counts, offsets, lengths, s_all, road_all = [], [], [], [], []
    off = 0
    for w, p in enumerate(paths):  # a handful of roads, once per scenario
        n = int(np.ceil(p.length_m / ds_m)) + 2
        s = np.arange(n) * ds_m
        counts.append(n)
        offsets.append(off)
        lengths.append(p.length_m)
        s_all.append(s)
        road_all.append(np.full(n, w))
        off += n
    s_all = np.concatenate(s_all) if s_all else np.zeros(0)
    en = np.zeros((s_all.size, 2))
    tangent = np.zeros((s_all.size, 2))
    for w, p in enumerate(paths):
        sl = slice(offsets[w], offsets[w] + counts[w])
        en[sl], tangent[sl] = p.geometry(np.minimum(s_all[sl], p.length_m), extend=s_all[sl] - p.length_m)
    X, _, J = frame.ground(en, jacobian=True)
    dX = np.einsum("nij,nj->ni", J, tangent)
    dX_dn = np.einsum("nij,nj->ni", J, np.stack([-tangent[:, 1], tangent[:, 0]], axis=-1))
    d2X = np.zeros_like(dX)
    for w in range(len(paths)):
        sl = slice(offsets[w], offsets[w] + counts[w])
        d2X[sl] = np.gradient(dX[sl], ds_m, axis=0)
    return RoadTable(ds_m, np.array(offsets, dtype=np.int64), np.array(counts, dtype=np.int64),
                     np.array(lengths, float), X, dX, d2X, en, tangent, dX_dn)


@dataclass(frozen=True)
class RoadSplits:
    """Where two roads that ran together part (a junction, seen from the roads).

    For road w, events ``offset[w]:offset[w + 1]`` sorted by ``s_m``: at arc length ``s_m[e]``
    of road w the road ``other[e]`` (at its arc length ``other_s_m[e]``), which coincided
    with w just before, leaves it. A road-constrained track on w that passes ``s_m[e]`` may
    belong to a target that takes ``other[e]`` there: the MHT branches onto it.
    """

    offset: np.ndarray
    s_m: np.ndarray
    other: np.ndarray
    other_s_m: np.ndarray

    def crossed(self, road, s0, s1):
        """Events of each road passed between arc lengths s0 < s <= s1: (item, event) index
        arrays, item indexing road / s0 / s1 (M,). Each item's events are those of its road
        from the first after s0 to the last at or before s1 (``_crossed_bounds``, one compiled
        pass; ``crossed_reference`` is the NumPy one, per road)."""
        a = np.empty(road.size, np.int64)
        b = np.empty(road.size, np.int64)
        _crossed_bounds(self.offset, self.s_m, np.ascontiguousarray(road, np.int64),
                        np.ascontiguousarray(s0, float), np.ascontiguousarray(s1, float), a, b)
        return _items_events(a, b)

    def crossed_reference(self, road, s0, s1):
        """``crossed`` in NumPy, one ``np.searchsorted`` per road with items (the reference of
        the compiled pass, tests/geometry/test_roads.py)."""
        lo = self.offset[road]
        hi = self.offset[road + 1]
        a = np.empty(road.size, np.int64)
        b = np.empty(road.size, np.int64)
        for w in np.unique(road):  # the roads with items
            sel = np.flatnonzero(road == w)
            seg = self.s_m[lo[sel[0]]:hi[sel[0]]]
            a[sel] = lo[sel] + np.searchsorted(seg, s0[sel], side="right")
            b[sel] = lo[sel] + np.searchsorted(seg, s1[sel], side="right")
        return _items_events(a, b)


def _items_events(a, b):
    """(item, event) of the event ranges a[i] <= event < b[i] of each item i (empty where b <= a)."""
    n = np.maximum(b - a, 0)
    item = np.repeat(np.arange(a.size), n)
    event = a[item] + (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n))
    return item, event


@njit(cache=True)
def _search_right(s_m, lo, hi, v):  # pragma: no cover - compiled
    """``lo + np.searchsorted(s_m[lo:hi], v, side="right")`` of a sorted, NaN-free s_m: the first
    index whose value is greater than v (hi if none; NaN v, as NumPy sorts NaN last, gives hi)."""
    while lo < hi:
        mid = (lo + hi) // 2
        if v < s_m[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def _crossed_bounds(offset, s_m, road, s0, s1, a, b):  # pragma: no cover - compiled
    """Per item i on road road[i]: a[i], b[i] the indices into s_m (within the road's events
    offset[w]:offset[w + 1], sorted) of its first event after s0[i] and after s1[i]."""
    for i in range(road.size):
        w = road[i]
        lo, hi = offset[w], offset[w + 1]
        a[i] = _search_right(s_m, lo, hi, s0[i])
        b[i] = _search_right(s_m, lo, hi, s1[i])


def road_splits(table: RoadTable, tol_m: float = 3.0, step: int = 5) -> RoadSplits:
    """Find where roads that ran together (within tol_m, same direction) part.

    Roads are compared at every ``step``-th sample (every 10 m with the 2 m table); a stretch
    where road w' lies within tol_m of road w, in the same direction, ends where the next
    common sample is missing; the end is an event of w unless road w ends there too.
    """
    from scipy.spatial import cKDTree

    W = table.count.size
    idx = np.concatenate([table.offset[w] + np.arange(0, table.count[w], step) for w in range(W)])
    road = np.repeat(np.arange(W), [len(range(0, c, step)) for c in table.count])
    s = (idx - table.offset[road]) * table.ds_m
    en, tan = table.en[idx], table.tangent_en[idx]
    pairs = cKDTree(en).query_pairs(tol_m, output_type="ndarray")
    if pairs.size:
        pairs = np.concatenate([pairs, pairs[:, ::-1]])
        i, j = pairs[:, 0], pairs[:, 1]
        keep = (road[i] != road[j]) & (np.einsum("ni,ni->n", tan[i], tan[j]) > 0.95)
        i, j = i[keep], j[keep]
    else:
        i = j = np.zeros(0, np.int64)
    if not i.size:
        return RoadSplits(np.zeros(W + 1, np.int64), np.zeros(0), np.zeros(0, np.int64), np.zeros(0))
    # per (w, w'), the common samples of w in order; a stretch ends where the next is not common
    order = np.lexsort((s[i], road[j], road[i]))
    i, j = i[order], j[order]
    gap = step * table.ds_m * 1.5
    same = (road[i][1:] == road[i][:-1]) & (road[j][1:] == road[j][:-1]) & (s[i][1:] - s[i][:-1] <= gap)
    last = np.append(~same, True)  # the last common sample of each stretch
    w, w2, sw, sw2 = road[i][last], road[j][last], s[i][last], s[j][last]
    inside = (sw < table.length_m[w] - gap) & (sw2 < table.length_m[w2] - gap)  # not where a road ends
    w, w2, sw, sw2 = w[inside], w2[inside], sw[inside], sw2[inside]
    o = np.lexsort((sw, w))
    w, w2, sw, sw2 = w[o], w2[o], sw[o], sw2[o]
    offset = np.searchsorted(w, np.arange(W + 1))
    return RoadSplits(offset.astype(np.int64), sw, w2.astype(np.int64), sw2)


@njit(cache=True)
def _refine_pick(road_en, e0, e1, Pinv, best, best_q, nearest, stride):  # pragma: no cover - compiled
    """The Mahalanobis searches' last step: the coarse best (best, its distance best_q) against
    the nearest sample in metres, then the nearest in the Mahalanobis distance among the samples
    within ``stride`` of the winner."""
    count = road_en.shape[0]
    a, b, c, d = Pinv[0, 0], Pinv[0, 1], Pinv[1, 0], Pinv[1, 1]
    j = nearest
    x, y = road_en[j, 0] - e0, road_en[j, 1] - e1
    q = x * (a * x + b * y) + y * (c * x + d * y)
    if q < best_q:
        best, best_q = j, q
    pick, pick_q = -1, np.inf
    for j in range(max(best - stride, 0), min(best + stride, count - 1) + 1):
        x, y = road_en[j, 0] - e0, road_en[j, 1] - e1
        q = x * (a * x + b * y) + y * (c * x + d * y)
        if q < pick_q:
            pick, pick_q = j, q
    return pick


@njit(cache=True)
def mahalanobis_nearest1(road_en, e0, e1, Pinv, nearest, radius, stride):  # pragma: no cover - compiled
    """``mahalanobis_nearest`` of one point (e0, e1) (m) with inverse covariance Pinv (2, 2),
    its nearest sample in metres ``nearest`` and search radius (m): the sample index. A device
    function (``mahalanobis_nearest`` calls it; ``mahalanobis_nearest_blocks1`` is its pruned twin,
    which the initiation kernels call)."""
    count = road_en.shape[0]
    a, b, c, d = Pinv[0, 0], Pinv[0, 1], Pinv[1, 0], Pinv[1, 1]
    r2 = radius * radius
    best, best_q = -1, np.inf
    for j in range(0, count, stride):
        x, y = road_en[j, 0] - e0, road_en[j, 1] - e1
        if x * x + y * y <= r2:
            q = x * (a * x + b * y) + y * (c * x + d * y)
            if q < best_q:
                best, best_q = j, q
    return _refine_pick(road_en, e0, e1, Pinv, best, best_q, nearest, stride)


@njit(cache=True)
def mahalanobis_nearest_blocks1(road_en, centre, reach, s_centre, s_reach, e0, e1, Pinv, nearest, radius,
                                stride):  # pragma: no cover - compiled
    """``mahalanobis_nearest1`` that skips the superblocks and blocks (``RoadTable._blocks``)
    lying wholly outside the radius: the same candidates in the same order, so the same sample
    (the skip test has ``nearest_sample1``'s margin over the rounding; each coarse sample is its
    block's first, within the block's reach of its centre, so stride must be the blocks' size,
    ``COARSE_STRIDE``). centre, reach, s_centre, s_reach: road w's ``_blocks(w)``."""
    nb = centre.shape[0]
    a, b, c, d = Pinv[0, 0], Pinv[0, 1], Pinv[1, 0], Pinv[1, 1]
    r2 = radius * radius
    best, best_q = -1, np.inf
    for sb in range(s_centre.shape[0]):
        x, y = s_centre[sb, 0] - e0, s_centre[sb, 1] - e1
        lim = (radius + s_reach[sb]) * (1.0 + 1e-12) + 1e-9
        if x * x + y * y > lim * lim:
            continue
        for k in range(sb * stride, min((sb + 1) * stride, nb)):
            x, y = centre[k, 0] - e0, centre[k, 1] - e1
            lim = (radius + reach[k]) * (1.0 + 1e-12) + 1e-9
            if x * x + y * y > lim * lim:
                continue
            j = k * stride
            x, y = road_en[j, 0] - e0, road_en[j, 1] - e1
            if x * x + y * y <= r2:
                q = x * (a * x + b * y) + y * (c * x + d * y)
                if q < best_q:
                    best, best_q = j, q
    return _refine_pick(road_en, e0, e1, Pinv, best, best_q, nearest, stride)


@njit(cache=True)
def mahalanobis_nearest(road_en, en, Pinv, nearest, radius, stride):  # pragma: no cover - compiled
    """For each point en[i] (n, 2) with inverse covariance Pinv[i]: among every ``stride``-th
    sample of road_en (count, 2) within ``radius[i]`` (m) of it and its nearest sample in metres
    ``nearest[i]``, the one nearest in the Mahalanobis distance; then the nearest among the
    samples within one stride of that one (``RoadTable.nearest_samples``; ties go to the first
    coarse candidate, then the nearest in metres, then the lowest index of the window).
    Tested against the plain NumPy search (``nearest_samples_reference``)."""
    n = en.shape[0]
    out = np.empty(n, np.int64)
    for i in range(n):
        out[i] = mahalanobis_nearest1(road_en, en[i, 0], en[i, 1], Pinv[i], nearest[i], radius[i], stride)
    return out


@njit(cache=True)
def nearest_sample1(road_en, centre, reach, s_centre, s_reach, stride, e0, e1, dsc2, dc2, cand):  # pragma: no cover
    """``nearest_sample`` of one point (e0, e1) (m): (index, distance m). dsc2 (>= ns,), dc2
    (>= nb,) float and cand (>= nb,) int64 are scratch. A device function: ``nearest_sample``
    and the initiation kernels (``tracking.initiation``) call it."""
    nb, ns = centre.shape[0], s_centre.shape[0]
    upper2 = np.inf
    for b in range(ns):
        x, y = s_centre[b, 0] - e0, s_centre[b, 1] - e1
        dsc2[b] = x * x + y * y
        upper2 = min(upper2, dsc2[b])
    upper = np.sqrt(upper2)
    nc = 0
    for sb in range(ns):  # the blocks of the superblocks that may hold the nearest
        lim = (upper + s_reach[sb]) * (1.0 + 1e-12) + 1e-9
        if dsc2[sb] > lim * lim:
            continue
        for b in range(sb * stride, min((sb + 1) * stride, nb)):
            x, y = centre[b, 0] - e0, centre[b, 1] - e1
            dc2[b] = x * x + y * y
            upper2 = min(upper2, dc2[b])
            cand[nc] = b
            nc += 1
    upper = np.sqrt(upper2)
    best, best_d2 = -1, np.inf
    for c in range(nc):
        b = cand[c]
        lim = (upper + reach[b]) * (1.0 + 1e-12) + 1e-9  # a margin over the square root's rounding
        if dc2[b] > lim * lim:  # every sample of the block lies farther than the best centre
            continue
        for j in range(b * stride, min((b + 1) * stride, road_en.shape[0])):
            x, y = road_en[j, 0] - e0, road_en[j, 1] - e1
            d2 = x * x + y * y
            if d2 < best_d2:
                best, best_d2 = j, d2
    return best, np.sqrt(best_d2)


@njit(cache=True)
def nearest_sample(road_en, centre, reach, s_centre, s_reach, stride, en):  # pragma: no cover - compiled
    """The sample of road_en (count, 2) nearest in metres to each point en (n, 2), and its
    distance: ((n,) index, (n,) m). Exact, by pruning: the superblocks of stride x stride samples
    (middle samples' (e, n) s_centre, reach s_reach) whose middle sample lies within the best middle
    sample's distance plus their reach are searched by block (centre, reach), the blocks that
    pass the same test sample by sample (ties: the lowest index). The tests (with a margin over
    the square root's rounding) only skip what cannot hold the nearest. Tested against scipy's
    k-d tree."""
    n, nb, ns = en.shape[0], centre.shape[0], s_centre.shape[0]
    out = np.empty(n, np.int64)
    dist = np.empty(n)
    dsc2 = np.empty(ns)
    dc2 = np.empty(nb)
    cand = np.empty(nb, np.int64)
    for i in range(n):
        out[i], dist[i] = nearest_sample1(road_en, centre, reach, s_centre, s_reach, stride, en[i, 0], en[i, 1],
                                          dsc2, dc2, cand)
    return out, dist
