"""Contact-point kinematics, for sphere pairs and sphere-wall contacts alike.

A contact between sphere i and a partner j (a sphere, or a wall: a partner of infinite
mass whose surface velocity at the contact point is given) is seen by the law as one
`Kinematics` record: the normal n (from j to i), the overlap, the levers from the centres
to the contact point, the effective radius and mass, the relative velocity of i's surface
with respect to j's at the contact point (predicted full step, seen by the damping, and
half step, seen by the tangential spring's increment), both angular velocities and the step.
"""

from __future__ import annotations

from collections import namedtuple

from numba import njit

# No 'nnan'/'ninf' so that NaN checks stay valid.
FM = {"nsz", "arcp", "contract", "afn"}

Kinematics = namedtuple("Kinematics", "nx ny nz delta li lj R meff inv_Ii inv_Ij vx vy vz hx hy hz "
                                      "wix wiy wiz wjx wjy wjz dt")
#: the partner of sphere i at a contact: its lever to the contact point, the effective radius and mass
#: of the pair, its inverse inertia (0: a wall), the velocity of its contact point (full step, half
#: step) and its angular velocity
Partner = namedtuple("Partner", "lj R meff inv_Ij ux uy uz hx hy hz wx wy wz")


@njit(inline="always", fastmath=FM)
def point_velocity(v, w, s, ax, ay, az):
    """Velocity v_s + w_s x a of the material point of sphere s at arm a from its centre."""
    return (v[s, 0] + w[s, 1] * az - w[s, 2] * ay,
            v[s, 1] + w[s, 2] * ax - w[s, 0] * az,
            v[s, 2] + w[s, 0] * ay - w[s, 1] * ax)


#: sphere i's own state at a contact, read once per sphere: radius, inverse inertia, velocity and
#: angular velocity (predicted full step), and both at the half step
Own = namedtuple("Own", "r inv_I vx vy vz wx wy wz hvx hvy hvz hwx hwy hwz")


@njit(inline="always", fastmath=FM)
def own_state(v, w, vh, wh, rad, invI, i):
    """Sphere i's Own record from the engine's per-sphere arrays."""
    return Own(rad[i], invI[i], v[i, 0], v[i, 1], v[i, 2], w[i, 0], w[i, 1], w[i, 2],
               vh[i, 0], vh[i, 1], vh[i, 2], wh[i, 0], wh[i, 1], wh[i, 2])


@njit(inline="always", fastmath=FM)
def _point_velocity(v, w, a):
    """Velocity v + w x a of a material point at arm a (3-tuples)."""
    return (v[0] + w[1] * a[2] - w[2] * a[1],
            v[1] + w[2] * a[0] - w[0] * a[2],
            v[2] + w[0] * a[1] - w[1] * a[0])


@njit(inline="always", fastmath=FM)
def contact_kinematics(own, n, delta, p, dt):
    """The Kinematics of sphere i (its Own record) at overlap delta along the normal n (from the
    partner to i) against the Partner p.  Scalars only: a kernel's per-sphere loop reads no
    array out of a tuple (numba counts references on each such read)."""
    nx, ny, nz = n
    li = own.r - 0.5 * delta               # the contact point sits at -li n from i's centre
    ax, ay, az = -li * nx, -li * ny, -li * nz
    vi = _point_velocity((own.vx, own.vy, own.vz), (own.wx, own.wy, own.wz), (ax, ay, az))
    hi = _point_velocity((own.hvx, own.hvy, own.hvz), (own.hwx, own.hwy, own.hwz), (ax, ay, az))
    return Kinematics(nx, ny, nz, delta, li, p.lj, p.R, p.meff, own.inv_I, p.inv_Ij,
                      vi[0] - p.ux, vi[1] - p.uy, vi[2] - p.uz, hi[0] - p.hx, hi[1] - p.hy, hi[2] - p.hz,
                      own.wx, own.wy, own.wz, p.wx, p.wy, p.wz, dt)
