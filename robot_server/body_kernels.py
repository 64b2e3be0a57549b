"""The body model's batched numerics, compiled (Numba): forward kinematics of every body and the lower bound on every
arm pair's clearance, one configuration at a time in a loop with no temporaries. The search scores 100-200
configurations a generation; the same figures as whole-array numpy cost 10-20 ms there, mostly in the overhead of a few
hundred small array operations, which a compiled loop does not have.

Every function takes plain arrays (the tables `BodyModel` builds from the MuJoCo model) and is compiled once per
machine (`shared.compiled`)."""

from __future__ import annotations

import numpy as np

from shared.compiled import compiled

# obstacle kinds in the tables (an obstacle is a MuJoCo geom; a pair with the other arm takes its capsule instead)
BOX, SPHERE, CAPSULE, CYLINDER = 0, 1, 2, 3
KIND_CODES = {"box": BOX, "sphere": SPHERE, "capsule": CAPSULE, "cylinder": CYLINDER}


@compiled
def fk(q: np.ndarray, order: np.ndarray, parent: np.ndarray, body_pos: np.ndarray, body_rot: np.ndarray,
       static_pos: np.ndarray, static_rot: np.ndarray, hinge_start: np.ndarray, hinge_joint: np.ndarray,
       hinge_axis: np.ndarray, hinge_anchor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions (N, nbody, 3) and rotations (N, nbody, 3, 3) of every body for joint angles q (N, nq).

    `order`: the bodies a joint moves, parents first; the hinges of body b are hinge_start[b]:hinge_start[b + 1],
    each turning its body about its own axis through its anchor (body frame), in MuJoCo's order."""
    n, nb = q.shape[0], parent.shape[0]
    pos = np.empty((n, nb, 3))
    rot = np.empty((n, nb, 3, 3))
    turn = np.empty((3, 3))
    r = np.empty((3, 3))
    for i in range(n):
        pos[i] = static_pos
        rot[i] = static_rot
        for b in order:
            p = parent[b]
            _compose(pos[i, p], rot[i, p], body_pos[b], body_rot[b], pos[i, b], r)
            for h in range(hinge_start[b], hinge_start[b + 1]):
                angle = q[i, hinge_joint[h]]
                _rodrigues(hinge_axis[h], angle, turn)
                # the origin moves by r (anchor - turn anchor); the axes become r turn
                for u in range(3):
                    d = 0.0
                    for v in range(3):
                        ta = 0.0
                        for w in range(3):
                            ta += turn[v, w] * hinge_anchor[h, w]
                        d += r[u, v] * (hinge_anchor[h, v] - ta)
                    pos[i, b, u] += d
                for u in range(3):
                    row0, row1, row2 = r[u, 0], r[u, 1], r[u, 2]
                    for v in range(3):
                        r[u, v] = row0 * turn[0, v] + row1 * turn[1, v] + row2 * turn[2, v]
            rot[i, b] = r
    return pos, rot


@compiled
def arm_points(pos: np.ndarray, rot: np.ndarray, bodies: np.ndarray, tips: np.ndarray, sites: np.ndarray,
               shoulder_l: int, shoulder_r: int, to_torso: np.ndarray) -> np.ndarray:
    """Each arm's elbow, wrist and hand tip (N, 6, 3) in the torso frame, centred between the shoulders, from the
    bodies' world frames (`fk`): point j is the origin of body bodies[j], and every third (a tip) adds its site, the
    position sites[arm] in body tips[arm]."""
    n = pos.shape[0]
    out = np.empty((n, 6, 3))
    p = np.empty(3)
    for i in range(n):
        for j in range(6):
            for u in range(3):
                p[u] = pos[i, bodies[j], u] - 0.5 * (pos[i, shoulder_l, u] + pos[i, shoulder_r, u])
            if j % 3 == 2:
                arm = j // 3
                for u in range(3):
                    for v in range(3):
                        p[u] += rot[i, tips[arm], u, v] * sites[arm, v]
            for u in range(3):
                out[i, j, u] = to_torso[u, 0] * p[0] + to_torso[u, 1] * p[1] + to_torso[u, 2] * p[2]
    return out


@compiled
def _compose(pos: np.ndarray, rot: np.ndarray, local_pos: np.ndarray, local_rot: np.ndarray, out_pos: np.ndarray,
             out_rot: np.ndarray) -> None:
    """A frame given in another's (pos (3,), rot (3, 3)) in the world: pos + rot local_pos, rot local_rot."""
    for u in range(3):
        x = pos[u]
        for v in range(3):
            x += rot[u, v] * local_pos[v]
            acc = 0.0
            for w in range(3):
                acc += rot[u, w] * local_rot[w, v]
            out_rot[u, v] = acc
        out_pos[u] = x


@compiled
def _rodrigues(axis: np.ndarray, angle: float, out: np.ndarray) -> None:
    """The rotation about a unit axis by an angle, into out (3, 3)."""
    s, c = np.sin(angle), np.cos(angle)
    x, y, z = axis[0], axis[1], axis[2]
    t = 1.0 - c
    out[0, 0], out[0, 1], out[0, 2] = c + t * x * x, t * x * y - s * z, t * x * z + s * y
    out[1, 0], out[1, 1], out[1, 2] = t * x * y + s * z, c + t * y * y, t * y * z - s * x
    out[2, 0], out[2, 1], out[2, 2] = t * x * z - s * y, t * y * z + s * x, c + t * z * z


@compiled
def primitive_sdf(kind: int, size: np.ndarray, lx: float, ly: float, lz: float) -> float:
    """Signed distance of a point in a primitive's own frame (box half sizes; sphere radius; capsule and cylinder
    radius and half length along z)."""
    if kind == BOX:
        dx, dy, dz = abs(lx) - size[0], abs(ly) - size[1], abs(lz) - size[2]
        out = np.sqrt(max(dx, 0.0) ** 2 + max(dy, 0.0) ** 2 + max(dz, 0.0) ** 2)
        return out + min(max(dx, dy, dz), 0.0)
    if kind == SPHERE:
        return np.sqrt(lx * lx + ly * ly + lz * lz) - size[0]
    if kind == CAPSULE:
        dz = lz - min(max(lz, -size[1]), size[1])
        return np.sqrt(lx * lx + ly * ly + dz * dz) - size[0]
    dr, dz = np.sqrt(lx * lx + ly * ly) - size[0], abs(lz) - size[1]  # cylinder
    return np.sqrt(max(dr, 0.0) ** 2 + max(dz, 0.0) ** 2) + min(max(dr, dz), 0.0)


@compiled
def clearance(pos: np.ndarray, rot: np.ndarray, cap_body: np.ndarray, cap_a: np.ndarray, cap_b: np.ndarray,
              cap_radius: np.ndarray, cap_samples: np.ndarray, cap_slack: np.ndarray, obs_body: np.ndarray,
              obs_kind: np.ndarray, obs_pos: np.ndarray, obs_rot: np.ndarray, obs_size: np.ndarray,
              pair_cap: np.ndarray, pair_other: np.ndarray, reach: float) -> np.ndarray:
    """Lower bounds (N, n_pairs) on the signed distance of every pair, at most `reach`: each capsule's axis sampled
    at cap_samples points, the smallest distance of a sample to the other geom (an obstacle o >= 0, or the surface of
    capsule -1 - o), minus the capsule's slack (its radius and half a sample spacing)."""
    n, n_caps, n_pairs = pos.shape[0], cap_body.shape[0], pair_cap.shape[0]
    out = np.empty((n, n_pairs))
    ends = np.empty((n_caps, 2, 3))
    centre = np.empty(3)
    axes = np.empty((3, 3))
    for i in range(n):
        for c in range(n_caps):
            b = cap_body[c]
            for u in range(3):
                ea, eb = pos[i, b, u], pos[i, b, u]
                for v in range(3):
                    ea += rot[i, b, u, v] * cap_a[c, v]
                    eb += rot[i, b, u, v] * cap_b[c, v]
                ends[c, 0, u], ends[c, 1, u] = ea, eb
        for k in range(n_pairs):
            c, o = pair_cap[k], pair_other[k]
            s = cap_samples[c]
            ax, ay, az = ends[c, 0, 0], ends[c, 0, 1], ends[c, 0, 2]
            sx, sy, sz = (ends[c, 1, 0] - ax) / (s - 1), (ends[c, 1, 1] - ay) / (s - 1), (ends[c, 1, 2] - az) / (s - 1)
            if o >= 0:  # an obstacle: its frame on this configuration (axes: the geom's, as columns)
                _compose(pos[i, obs_body[o]], rot[i, obs_body[o]], obs_pos[o], obs_rot[o], centre, axes)
            kind, size = obs_kind[max(o, 0)], obs_size[max(o, 0)]
            # the axis's middle and half length: a pair whose middle is out of reach by more than the half length
            # is out of reach at every sample (the distance is 1-Lipschitz along the axis), and takes no samples
            mx, my, mz = ax + 0.5 * (s - 1) * sx, ay + 0.5 * (s - 1) * sy, az + 0.5 * (s - 1) * sz
            half = 0.5 * (s - 1) * np.sqrt(sx * sx + sy * sy + sz * sz)
            if _to_other(o, mx, my, mz, ends, cap_radius, kind, size, centre, axes) - half - cap_slack[c] < reach:
                best = np.inf
                for j in range(s):
                    best = min(best, _to_other(o, ax + j * sx, ay + j * sy, az + j * sz, ends, cap_radius, kind, size,
                                               centre, axes))
                out[i, k] = min(best - cap_slack[c], reach)
            else:
                out[i, k] = reach
    return out


@compiled
def _to_other(o: int, px: float, py: float, pz: float, ends: np.ndarray, cap_radius: np.ndarray, kind: int,
              size: np.ndarray, centre: np.ndarray, axes: np.ndarray) -> float:
    """Signed distance of a world point to a pair's other geom: obstacle o >= 0 (kind, size, centre and axes), or the
    surface of the other arm's capsule -1 - o (its axis `ends`, less its radius)."""
    if o < 0:
        d = -1 - o
        qx, qy, qz = ends[d, 0, 0], ends[d, 0, 1], ends[d, 0, 2]
        return _to_segment(px - qx, py - qy, pz - qz, ends[d, 1, 0] - qx, ends[d, 1, 1] - qy,
                           ends[d, 1, 2] - qz) - cap_radius[d]
    return _sdf(kind, size, px - centre[0], py - centre[1], pz - centre[2], axes)


@compiled
def _sdf(kind: int, size: np.ndarray, rx: float, ry: float, rz: float, axes: np.ndarray) -> float:
    """Signed distance of a point at world offset r from a geom's centre (axes: the geom's axes as columns)."""
    return primitive_sdf(kind, size, rx * axes[0, 0] + ry * axes[1, 0] + rz * axes[2, 0],
                         rx * axes[0, 1] + ry * axes[1, 1] + rz * axes[2, 1],
                         rx * axes[0, 2] + ry * axes[1, 2] + rz * axes[2, 2])


@compiled
def _to_segment(rx: float, ry: float, rz: float, ux: float, uy: float, uz: float) -> float:
    """Distance of a point at offset r from a segment's start to the segment (start + t u, t in [0, 1])."""
    t = min(max((rx * ux + ry * uy + rz * uz) / max(ux * ux + uy * uy + uz * uz, 1e-12), 0.0), 1.0)
    ex, ey, ez = rx - t * ux, ry - t * uy, rz - t * uz
    return np.sqrt(ex * ex + ey * ey + ez * ez)
