"""The sensors' inner loops compiled with numba: beams against walls, blocks and robots, and sight lines against
occluders. Each loop does the arithmetic of the numpy expressions it replaced, in the same order, so the
readings are the same to the bit.

Two details carry that: numpy's complex product, on the machines seen here, is (ar br - ai bi) and (ar bi + ai
br) each with one fused multiply-add, so `_times` uses the same two; and np.fmin, np.fmax, np.minimum and
np.maximum differ only in what they do with nan, which `_fmin` and friends copy. Nothing here is built with
fastmath, so the compiler fuses nothing else.
"""
from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

_INF = math.inf
_WINDOW_MARGIN = 1e-6     # beam-index slack so the angular window never drops a grazing beam
_KERNEL = dict(cache=True, nogil=True, error_model="numpy")   # numpy's x / 0: inf or nan, no exception


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c with one rounding."""
    def codegen(context, builder, signature, args):
        double = ir.DoubleType()
        fma = builder.module.declare_intrinsic("llvm.fma", [double], ir.FunctionType(double, [double] * 3))
        return builder.call(fma, args)
    return types.float64(types.float64, types.float64, types.float64), codegen


@njit(inline="always")
def _times(ar, ai, br, bi):
    """The complex product (ar + i ai)(br + i bi) as numpy computes it."""
    return _fma(ar, br, -(ai * bi)), _fma(ar, bi, ai * br)


@njit(inline="always")
def _fmin(a, b):      # np.fmin: nan only when both are
    return b if a != a or b < a else a


@njit(inline="always")
def _fmax(a, b):      # np.fmax
    return b if a != a or b > a else a


@njit(inline="always")
def _minimum(a, b):   # np.minimum: nan wins
    return a if a != a or a <= b else b


@njit(inline="always")
def _maximum(a, b):   # np.maximum
    return a if a != a or a >= b else b


@njit(inline="always")
def _entry(t1x, t2x, t1y, t2y):
    """(near, far) line parameters of a slab test from the two crossings of each axis."""
    return (_maximum(_fmin(t1x, t2x), _fmin(t1y, t2y)), _minimum(_fmax(t1x, t2x), _fmax(t1y, t2y)))


@njit(**_KERNEL)
def wall_ranges(xy, cs, beams, extent, inside, blocks, loose, cull_reach, max_range, out):
    """Fill out (N, beams) with each beam's distance to the nearest wall, at most max_range.

    xy, cs: (N, 2) centres and (cos, sin) of headings; beams: (beams, 2) unit directions in the robot's frame;
    extent: (width, height); inside: every centre strictly inside the arena box; blocks: (K, 4) x_min, y_min,
    x_max, y_max; loose: (L, 4) wall start and extent x, y, dx, dy; cull_reach: blocks further than its square
    root from a robot are skipped for it (negative: none is).
    """
    n, count = out.shape
    width, height = extent[0], extent[1]
    near_block = np.ones(len(blocks), dtype=np.bool_)
    for i in range(n):
        x, y, c, s = xy[i, 0], xy[i, 1], cs[i, 0], cs[i, 1]
        for k in range(len(blocks)):
            if cull_reach >= 0.0:
                dx = _maximum(_maximum(blocks[k, 0] - x, x - blocks[k, 2]), 0.0)
                dy = _maximum(_maximum(blocks[k, 1] - y, y - blocks[k, 3]), 0.0)
                near_block[k] = dx * dx + dy * dy <= cull_reach
        for b in range(count):
            dx, dy = _times(c, s, beams[b, 0], beams[b, 1])
            ix, iy = 1.0 / dx, 1.0 / dy
            if inside:   # a beam leaves through the wall it runs toward
                r = _fmin(_fmax((width - x) * ix, -x * ix), _fmax((height - y) * iy, -y * iy))
            else:
                r = _box_entry_or_exit(x, y, dx, dy, width, height)
            for k in range(len(blocks)):
                if near_block[k]:
                    r = _fmin(r, _block_hit(blocks[k], x, y, ix, iy))
            if len(loose):
                r = _fmin(r, _loose_hit(loose, x, y, dx, dy))
            out[i, b] = _minimum(r, max_range)


@njit(inline="always")
def _block_hit(block, x, y, ix, iy):
    """Where a beam from (x, y) with 1 / direction (ix, iy) meets the block: where it enters it, or from inside
    where it leaves; inf where it misses."""
    near, far = _entry((block[0] - x) * ix, (block[2] - x) * ix, (block[1] - y) * iy, (block[3] - y) * iy)
    t = near if near >= 0.0 else far
    return t if near <= far and far >= 0.0 else _INF


@njit(inline="always")
def _box_entry_or_exit(x, y, dx, dy, width, height):
    """The general slab test against the arena box, for centres on or outside its edge."""
    sx = 1e-12 if abs(dx) < 1e-12 else dx
    sy = 1e-12 if abs(dy) < 1e-12 else dy
    t1x, t2x, t1y, t2y = -x / sx, (width - x) / sx, -y / sy, (height - y) / sy
    near = _maximum(_minimum(t1x, t2x), _minimum(t1y, t2y))
    far = _minimum(_maximum(t1x, t2x), _maximum(t1y, t2y))
    if near <= far and far >= 0.0:
        return near if near >= 0.0 else far
    return _INF


@njit(inline="always")
def _loose_hit(loose, x, y, dx, dy):
    """Nearest crossing of a beam o + t d with the walls a + u e, w = a - o: t = (w x e) / (d x e),
    u = (w x d) / (d x e); a parallel wall gives u inf or nan, which fails."""
    nearest = _INF
    for k in range(len(loose)):
        ex, ey = loose[k, 2], loose[k, 3]
        wx, wy = loose[k, 0] - x, loose[k, 1] - y
        inverse = 1.0 / (dx * ey - dy * ex)
        t = (wx * ey - wy * ex) * inverse
        u = (wx * dy - wy * dx) * inverse
        nearest = _minimum(nearest, t if t >= 0.0 and u >= 0.0 and u <= 1.0 else _INF)
    return nearest


@njit(**_KERNEL)
def robot_hits(heading, offset, distance, bearing, overlap, window, shifts, beams, body_half, ranges):
    """Lower ranges (N, beams) where beams hit other robots' rectangles.

    heading: (N,) complex headings; offset, distance, bearing: (N, columns) from each robot to each other one
    (robots first); overlap: some centre lies inside another robot's circumcircle; window: (max_range + radius,
    radius, beams per radian, index of the first beam's angle); shifts: the angular shifts (radians) of the
    field's window; beams: (beams, 2) unit directions; body_half: (N, 2) each robot's half extents. Only the
    beams in the angular window of a target's circumcircle (the largest body's) are tested against it.
    """
    n, count = ranges.shape
    reach, radius, per_radian, first = window[0], window[1], window[2], window[3]
    for v in range(n):
        for target in range(n):
            d = distance[v, target]
            if not d < reach:   # also the robot itself: inf
                continue
            ratio = radius / d
            half = math.asin(_minimum(ratio, 1.0) if overlap else ratio) * per_radian + _WINDOW_MARGIN
            centre = bearing[v, target] * per_radian - first
            unheading = heading[target].conjugate()
            tr, ti = _times(heading[v].real, heading[v].imag, unheading.real, unheading.imag)
            ox, oy = _times(offset[v, target].real, offset[v, target].imag, unheading.real, unheading.imag)
            for k in range(len(shifts)):
                middle = centre + shifts[k] * per_radian if len(shifts) > 1 else centre
                lo = _maximum(_ceil(middle - half), 0.0)
                hi = _minimum(_floor(middle + half), count - 1.0)
                if overlap and d <= radius:   # from inside, the unshifted window is every beam, the others none
                    lo, hi = 0.0, (count - 1.0 if shifts[k] == 0.0 else -1.0)
                for b in range(int(lo), int(hi) + 1):
                    _lower_by_hit(ranges, v, b, tr, ti, ox, oy, beams, body_half[target], overlap)


@njit(**_KERNEL)
def noisy_ranges(ranges, noise, noise_std, max_range, out):
    """out (float32) = ranges + noise * noise_std, clipped to [0, max_range]: what `noise *= std; ranges += noise;
    np.maximum(ranges, 0.0, out=ranges); np.minimum(ranges, max_range, out=out)` computes, in one call."""
    n, count = ranges.shape
    for v in range(n):
        for b in range(count):
            out[v, b] = _minimum(_maximum(ranges[v, b] + noise[v, b] * noise_std, 0.0), max_range)


@njit(inline="always")
def _ceil(value):
    return float(math.ceil(value))


@njit(inline="always")
def _floor(value):
    return float(math.floor(value))


@njit(inline="always")
def _lower_by_hit(ranges, v, b, tr, ti, ox, oy, beams, body_half, overlap):
    """Beam b of robot v against a target rectangle, in the target's frame: turn (tr, ti) takes the beam into
    it and (ox, oy) is minus the viewer's centre there."""
    dx, dy = _times(tr, ti, beams[b, 0], beams[b, 1])
    hx, hy = body_half[0], body_half[1]   # the target's
    near, far = _entry((-hx + ox) / dx, (hx + ox) / dx, (-hy + oy) / dy, (hy + oy) / dy)
    if overlap and not near >= 0.0:   # a beam from inside a rectangle meets it where it leaves
        near = far
    if near <= far and far >= 0.0 and near < ranges[v, b]:
        ranges[v, b] = near


@njit(inline="always")
def _line_cut(viewer, other, static_reach, position, unheading, offset, occluders, boxes, body_half, cull):
    """Whether the sight line from robot `viewer` to column `other` (robots first, then beacons) is cut before
    its end by a static occluder (before the line parameter static_reach: 1 at its end) or by a robot other than
    the two it joins.

    position, unheading: (N,) complex centres and conjugate headings; offset: (N, columns) complex, other minus
    viewer; occluders: (S, 6) centre x, y, the turn into the occluder's frame re, im, and half extents; boxes:
    (S, 4) their axis-aligned boxes; body_half: (N, 2) each robot's half extents; cull: (margin, the largest
    radius of a body) to test only occluders whose boxes meet the line's, or None for all.
    """
    px, py = position[viewer].real, position[viewer].imag
    sx, sy = offset[viewer, other].real, offset[viewer, other].imag
    x0, x1 = min(px, px + sx), max(px, px + sx)
    y0, y1 = min(py, py + sy), max(py, py + sy)
    if cull is not None:
        x0, x1, y0, y1 = x0 - cull[0], x1 + cull[0], y0 - cull[0], y1 + cull[0]
    for k in range(len(occluders)):
        if cull is not None and not (x0 <= boxes[k, 2] and x1 >= boxes[k, 0] and y0 <= boxes[k, 3]
                                     and y1 >= boxes[k, 1]):
            continue
        if _cuts(px - occluders[k, 0], py - occluders[k, 1], sx, sy, occluders[k, 2], occluders[k, 3],
                 occluders[k, 4], occluders[k, 5], static_reach):
            return True
    for j in range(len(position)):
        if j == viewer or j == other:   # the two robots a line joins never cut it
            continue
        qx, qy = position[j].real, position[j].imag
        if cull is not None:
            r = cull[1]
            if not (x0 <= qx + r and x1 >= qx - r and y0 <= qy + r and y1 >= qy - r):
                continue
        turn = unheading[j]
        if _cuts(px - qx, py - qy, sx, sy, turn.real, turn.imag, body_half[j, 0], body_half[j, 1], 1.0):
            return True
    return False


@njit(inline="always")
def _cuts(wx, wy, sx, sy, tr, ti, hx, hy, reach):
    """Whether the line from w (the viewer minus the occluder's centre) along s, both turned by (tr, ti) into
    the occluder's frame, crosses the rectangle of half extents (hx, hy) before the line parameter reach; a line
    that starts inside meets it where it leaves, and one along a wall's own line gets nan: no crossing."""
    ox, oy = _times(wx, wy, tr, ti)
    dx, dy = _times(sx, sy, tr, ti)
    near, far = _entry((-hx - ox) / dx, (hx - ox) / dx, (-hy - oy) / dy, (hy - oy) / dy)
    return near <= far and far >= 0.0 and (near if near >= 0.0 else far) < reach


@njit(**_KERNEL)
def pair_geometry(poses, beacons, extent, xy, cs, unheading, offset, local, distance):
    """Each robot's view of every robot and beacon: fills xy (N, 2) the centres, cs (N, 2) cos and sin of the
    headings, unheading (N,), offset (N, columns) other minus robot (robots first, then the beacons, (K, 2)), local
    (2, N, columns) the same offsets in the robot's frame, and distance (N, columns), inf from a robot to itself.

    Returns (the smallest distance between two robots, whether every centre is strictly inside the arena box).
    """
    n, columns = distance.shape
    width, height = extent[0], extent[1]
    for i in range(n):
        xy[i, 0], xy[i, 1] = poses[i, 0], poses[i, 1]
        cs[i, 0], cs[i, 1] = math.cos(poses[i, 2]), math.sin(poses[i, 2])
        unheading[i] = complex(cs[i, 0], -cs[i, 1])
    nearest, inside = _INF, True
    for i in range(n):
        px, py = poses[i, 0], poses[i, 1]
        inside = inside and 0.0 < px < width and 0.0 < py < height
        for j in range(columns):
            if j < n:
                dx, dy = poses[j, 0] - px, poses[j, 1] - py
            else:
                dx, dy = beacons[j - n, 0] - px, beacons[j - n, 1] - py
            offset[i, j] = complex(dx, dy)
            local[0, i, j], local[1, i, j] = _times(dx, dy, cs[i, 0], -cs[i, 1])
            d = _INF if j == i else math.hypot(dx, dy)
            distance[i, j] = d
            if j < n and d < nearest:
                nearest = d
    return nearest, inside


@njit(**_KERNEL)
def visible_lines(distance, bearing, reach, half_fov, tolerance, with_beacons, position, unheading, offset,
                  occluders, boxes, body_half, cull, seen_index, seen_range, seen_bearing):
    """Every (robot, other) pair in a finder's range and field of view whose sight line nothing cuts: writes
    their flat indices (robot * columns + other), distances and bearings, in index order, and returns how many.

    reach, half_fov, tolerance: per column (robots, then beacons), the finder's range (negative: not looked
    for), half field of view, and how far before a beacon a static occluder may cut the line to it; the rest
    as _line_cut.
    """
    n, columns = distance.shape
    count = 0
    for i in range(n):
        for j in range(columns):
            d = distance[i, j]
            if not (d < reach[j] and abs(bearing[i, j]) <= half_fov[j]):
                continue
            static_reach = (d - tolerance[j]) / d if with_beacons else 1.0
            if not _line_cut(i, j, static_reach, position, unheading, offset, occluders, boxes, body_half, cull):
                seen_index[count], seen_range[count], seen_bearing[count] = i * columns + j, d, bearing[i, j]
                count += 1
    return count
