"""Compiled geometry of the layer analysis: sphere-box volumes and height maps.

The volume of a sphere inside an axis-aligned box is integrated over z of the
exact (closed-form) area of the disc slice inside the box rectangle.  The slice
area is piecewise analytic in z; its kinks (where the slice circle touches a box
edge or a corner) are found in closed form and each smooth piece is integrated
by Gauss-Legendre after a cosine change of variable, which removes the
square-root endpoint behaviour of the circle-segment terms.  The result agrees
with the exact spherical-cap, octant and quadrant values to ~1e-9 (tests).

All kernels take sphere-centred or absolute SI coordinates and are compiled with
numba; the per-sphere loops run in parallel over chunks with thread-private
accumulators (no data races).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

_GL_POINTS = 16
_GL_S, _GL_W = np.polynomial.legendre.leggauss(_GL_POINTS)
# Gauss-Legendre on s in [0, 1] for the cosine map z = p + (q-p) (1 - cos(pi s)) / 2.
GL_S = 0.5 * (_GL_S + 1.0)
GL_W = 0.5 * _GL_W
GL_MAP = 0.5 * (1.0 - np.cos(np.pi * GL_S))            # (z - p) / (q - p)
GL_JAC = 0.5 * np.pi * np.sin(np.pi * GL_S) * GL_W       # dz / (q - p) times weight


@nb.njit(cache=True, fastmath=False, inline="always")
def _segment_above(v, rho):
    """Area of the disc (radius rho, centre 0) on the side {V > v} of a line."""
    if v >= rho:
        return 0.0
    if v <= -rho:
        return math.pi * rho * rho
    c = v / rho
    return rho * rho * math.acos(c) - v * math.sqrt(max(rho * rho - v * v, 0.0))


@nb.njit(cache=True, fastmath=False, inline="always")
def _prim(x, rho):
    """Antiderivative of sqrt(rho^2 - x^2) for |x| <= rho."""
    c = min(max(x / rho, -1.0), 1.0)
    return 0.5 * (x * math.sqrt(max(rho * rho - x * x, 0.0)) + rho * rho * math.asin(c))


@nb.njit(cache=True, fastmath=False, inline="always")
def _quadrant_core(x, y, rho):
    """Area of the disc in {X > x, Y > y} for x, y >= 0."""
    if x * x + y * y >= rho * rho:
        return 0.0
    xm = math.sqrt(rho * rho - y * y)
    return _prim(xm, rho) - _prim(x, rho) - y * (xm - x)


@nb.njit(cache=True, fastmath=False)
def _quadrant(x, y, rho):
    """Area of the disc (radius rho, centre 0) in {X > x, Y > y}, any signs."""
    ax = abs(x)
    ay = abs(y)
    c = _quadrant_core(ax, ay, rho)
    if x >= 0.0 and y >= 0.0:
        return c
    if x < 0.0 and y >= 0.0:
        return _segment_above(y, rho) - c
    if x >= 0.0 and y < 0.0:
        return _segment_above(x, rho) - c
    return _segment_above(y, rho) - _segment_above(ax, rho) + c


@nb.njit(cache=True, fastmath=False)
def disc_rectangle_area(rho, x0, x1, y0, y1):
    """Exact area of the disc (radius rho, centre 0) inside [x0, x1] x [y0, y1]."""
    if rho <= 0.0 or x1 <= x0 or y1 <= y0:
        return 0.0
    a = (_quadrant(x0, y0, rho) - _quadrant(x1, y0, rho)
         - _quadrant(x0, y1, rho) + _quadrant(x1, y1, rho))
    return max(a, 0.0)


@nb.njit(cache=True, fastmath=False, inline="always")
def _add_breakpoints(bp, nbp, h2, za, zb):
    """Append +-sqrt(h2) to bp where they fall inside (za, zb); return the new count."""
    if h2 > 0.0:
        h = math.sqrt(h2)
        if za < h < zb:
            bp[nbp] = h
            nbp += 1
        if za < -h < zb:
            bp[nbp] = -h
            nbp += 1
    return nbp


@nb.njit(cache=True, fastmath=False)
def sphere_box_volume(r, x0, x1, y0, y1, z0, z1, gl_map, gl_jac):
    """Volume of the sphere (radius r, centre 0) inside the box [x0,x1]x[y0,y1]x[z0,z1].

    Box coordinates are relative to the sphere centre.
    """
    za = max(z0, -r)
    zb = min(z1, r)
    if zb <= za or x1 <= x0 or y1 <= y0 or x1 <= -r or x0 >= r or y1 <= -r or y0 >= r:
        return 0.0
    if x0 <= -r and x1 >= r and y0 <= -r and y1 >= r:
        # the whole slice lies inside: integrate pi (r^2 - z^2) exactly
        return math.pi * (r * r * (zb - za) - (zb ** 3 - za ** 3) / 3.0)
    # kinks of the slice area: slice circle tangent to an edge or through a corner
    bp = np.empty(18)
    nbp = 0
    bp[nbp] = za
    nbp += 1
    bp[nbp] = zb
    nbp += 1
    r2 = r * r
    ed = np.empty(4)
    ed[0] = x0
    ed[1] = x1
    ed[2] = y0
    ed[3] = y1
    for i in range(4):
        nbp = _add_breakpoints(bp, nbp, r2 - ed[i] * ed[i], za, zb)
    for i in range(2):
        for j in range(2, 4):
            nbp = _add_breakpoints(bp, nbp, r2 - ed[i] * ed[i] - ed[j] * ed[j], za, zb)
    pts = np.sort(bp[:nbp])
    vol = 0.0
    for k in range(nbp - 1):
        p = pts[k]
        q = pts[k + 1]
        L = q - p
        if L <= 0.0:
            continue
        s = 0.0
        for m in range(gl_map.shape[0]):
            z = p + L * gl_map[m]
            rho2 = r2 - z * z
            if rho2 > 0.0:
                s += gl_jac[m] * disc_rectangle_area(math.sqrt(rho2), x0, x1, y0, y1)
        vol += L * s
    return vol


@nb.njit(cache=True, fastmath=False, inline="always")
def _y_image(y, im, period):
    """Image im of a y coordinate on a periodic bed: y, y - period, y + period (im = 0, 1, 2)."""
    if im == 1:
        return y - period
    if im == 2:
        return y + period
    return y


@nb.njit(cache=True, parallel=True, fastmath=False)
def _region_mass_kernel(pos, rad, rho_eff, spec, use, xe, ye, z0, z1, period_y,
                        nspec, nchunks, gl_map, gl_jac):
    n = pos.shape[0]
    nx = xe.shape[0] - 1
    ny = ye.shape[0] - 1
    acc = np.zeros((nchunks, nx, ny, nspec))
    chunk = (n + nchunks - 1) // nchunks
    for c in nb.prange(nchunks):
        i0 = c * chunk
        i1 = min(n, i0 + chunk)
        for i in range(i0, i1):
            if not use[i]:
                continue
            r = rad[i]
            cz = pos[i, 2]
            if cz + r <= z0 or cz - r >= z1:
                continue
            cx = pos[i, 0]
            if cx + r <= xe[0] or cx - r >= xe[nx]:
                continue
            vfull = 4.0 / 3.0 * math.pi * r * r * r
            nimg = 3 if period_y > 0.0 else 1
            for im in range(nimg):
                cy = _y_image(pos[i, 1], im, period_y)
                if cy + r <= ye[0] or cy - r >= ye[ny]:
                    continue
                # sub-regions overlapped by the sphere's bounding box
                ix0 = np.searchsorted(xe, cx - r, side="right") - 1
                ix1 = np.searchsorted(xe, cx + r, side="left") - 1
                iy0 = np.searchsorted(ye, cy - r, side="right") - 1
                iy1 = np.searchsorted(ye, cy + r, side="left") - 1
                ix0 = max(ix0, 0)
                iy0 = max(iy0, 0)
                ix1 = min(ix1, nx - 1)
                iy1 = min(iy1, ny - 1)
                for ix in range(ix0, ix1 + 1):
                    for iy in range(iy0, iy1 + 1):
                        bx0 = xe[ix] - cx
                        bx1 = xe[ix + 1] - cx
                        by0 = ye[iy] - cy
                        by1 = ye[iy + 1] - cy
                        bz0 = z0 - cz
                        bz1 = z1 - cz
                        if (bx0 <= -r and bx1 >= r and by0 <= -r and by1 >= r
                                and bz0 <= -r and bz1 >= r):
                            v = vfull
                        else:
                            v = sphere_box_volume(r, bx0, bx1, by0, by1, bz0, bz1, gl_map, gl_jac)
                        acc[c, ix, iy, spec[i]] += v * rho_eff[i]
    out = np.zeros((nx, ny, nspec))
    for c in range(nchunks):
        out += acc[c]
    return out


def region_masses(position_m, radius_m, density_kg_m3, species, use, x_edges_m, y_edges_m,
                  z_min_m, z_max_m, period_y_m=0.0, n_species=None):
    """Mass (kg) of each species inside each box of a regular x-y grid of boxes.

    Boxes are [x_edges[i], x_edges[i+1]] x [y_edges[j], y_edges[j+1]] x [z_min, z_max];
    spheres straddling a face contribute the exact volume inside times their
    density.  With period_y_m > 0 the y images at +-period are counted too, so a
    sphere crossing y1 contributes its part at y0.  Returns (nx, ny, n_species).
    """
    species = np.ascontiguousarray(species, dtype=np.int64)
    nspec = int(n_species if n_species is not None else (species.max() + 1 if len(species) else 1))
    nchunks = max(1, min(4 * nb.get_num_threads(), max(1, len(radius_m) // 64)))
    return _region_mass_kernel(
        np.ascontiguousarray(position_m, dtype=np.float64),
        np.ascontiguousarray(radius_m, dtype=np.float64),
        np.ascontiguousarray(density_kg_m3, dtype=np.float64),
        species, np.ascontiguousarray(use, dtype=np.bool_),
        np.ascontiguousarray(x_edges_m, dtype=np.float64),
        np.ascontiguousarray(y_edges_m, dtype=np.float64),
        float(z_min_m), float(z_max_m), float(period_y_m), nspec, nchunks, GL_MAP, GL_JAC)


@nb.njit(cache=True, parallel=True, fastmath=False)
def _height_map_kernel(pos, rad, order, col_start, x0, dx, nx, y0, dy, ny, period_y, reach, floor):
    """Highest sphere surface above each grid cell centre; parallel over x columns."""
    hmap = np.full((nx, ny), floor)
    ncol = col_start.shape[0] - 1
    for ix in nb.prange(nx):
        xg = x0 + (ix + 0.5) * dx
        # bucket b holds the spheres centred in grid column b - 1 (columns -1..nx)
        b0 = max(ix + 1 - reach, 0)
        b1 = min(ix + 1 + reach, ncol - 1)
        for b in range(b0, b1 + 1):
            for k in range(col_start[b], col_start[b + 1]):
                i = order[k]
                r = rad[i]
                ddx = xg - pos[i, 0]
                rem = r * r - ddx * ddx
                if rem <= 0.0:
                    continue
                half = math.sqrt(rem)
                nimg = 3 if period_y > 0.0 else 1
                for im in range(nimg):
                    cy = _y_image(pos[i, 1], im, period_y)
                    j0 = int(math.ceil((cy - half - y0) / dy - 0.5))
                    j1 = int(math.floor((cy + half - y0) / dy - 0.5))
                    j0 = max(j0, 0)
                    j1 = min(j1, ny - 1)
                    for j in range(j0, j1 + 1):
                        ddy = y0 + (j + 0.5) * dy - cy
                        h2 = rem - ddy * ddy
                        if h2 >= 0.0:
                            h = pos[i, 2] + math.sqrt(h2)
                            if h > hmap[ix, j]:
                                hmap[ix, j] = h
    return hmap


def height_map(position_m, radius_m, x_range_m, y_range_m, step_m, floor_m, period_y_m=0.0):
    """Height (m) of the highest sphere surface point above a grid of cell centres.

    Grid cells of about `step_m` cover x_range x y_range; cells no sphere covers
    get `floor_m`.  Returns (x_centres, y_centres, heights[nx, ny]).
    """
    x0, x1 = map(float, x_range_m)
    y0, y1 = map(float, y_range_m)
    nx = max(1, int(math.ceil((x1 - x0) / step_m)))
    ny = max(1, int(math.ceil((y1 - y0) / step_m)))
    dx = (x1 - x0) / nx
    dy = (y1 - y0) / ny
    pos = np.ascontiguousarray(position_m, dtype=np.float64).reshape(-1, 3)
    rad = np.ascontiguousarray(radius_m, dtype=np.float64)
    xc = x0 + (np.arange(nx) + 0.5) * dx
    yc = y0 + (np.arange(ny) + 0.5) * dy
    if len(rad) == 0:
        return xc, yc, np.full((nx, ny), float(floor_m))
    # bucket spheres by the grid column of their centre (clipped to the map)
    col = np.clip(np.floor((pos[:, 0] - x0) / dx).astype(np.int64), -1, nx)
    keep = (pos[:, 0] + rad > x0) & (pos[:, 0] - rad < x1)
    col = np.where(keep, col, -2)
    idx = np.nonzero(keep)[0]
    order = idx[np.argsort(col[idx] + 1, kind="stable")]
    counts = np.bincount(col[idx] + 1, minlength=nx + 2)          # bins -1..nx shifted by 1
    col_start = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    reach = int(math.ceil(rad.max() / dx)) + 1
    hm = _height_map_kernel(pos, rad, order, col_start, x0, dx, nx, y0, dy, ny,
                            float(period_y_m), reach, float(floor_m))
    return xc, yc, hm
