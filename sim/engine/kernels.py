"""Numba kernels of the batched engine: one episode per loop iteration, parallel over episodes.

Every episode owns a SplitMix64 stream (``state.rng[b]``) that only its own draws advance, so an episode's
trajectory depends on its seed alone, never on its position in the batch or on the number of threads.
Numbers follow the Prisoner Escape spec (prisoner_escape.md; its section numbers are in the comments); the
world (``W``), the pursuer types (``P``), the heuristic constants (``H``) and the reward constants (``R``) are
namedtuples built by ``sim.engine.BatchedEngine`` from a ``DomainConfig``.

Why one file of about 700 lines: numba's on-disk cache checks only the source file of the function it compiled,
so a kernel that called an edited jitted function in another file would keep running the stale machine code from
its cache. With the whole step (motion, pursuit heuristic, detection, observation, reward) in this one file, any
edit here invalidates every kernel that depends on it. The one exception is SplitMix64's mix (``rng.py``), shared
with the policies' action noise: an edit there must also delete ``sim/engine/__pycache__/*.nbi``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .rng import GOLDEN, mix64_jit

# Leg kinds of the pursuit heuristic (§11).
LEG_GOTO = 1  # 'l'
LEG_SPIRAL = 2  # 'ls'
LEG_DIRECTION = 3  # 'd'
QUEUE_CAPACITY = 16

REWARD_NONE = 0
REWARD_RL = 1
REWARD_PIECE = 2

_INV53 = 1.0 / 9007199254740992.0


# ----------------------------------------------------------------------------------------------- randomness
@njit(cache=True, _nrt=False)
def rng_next(rng, b):
    z = rng[b] + GOLDEN
    rng[b] = z
    return mix64_jit(z)


@njit(cache=True, _nrt=False)
def rng_uniform(rng, b):
    return float(rng_next(rng, b) >> np.uint64(11)) * _INV53


@njit(cache=True, _nrt=False)
def rng_int(rng, b, lo, hi):
    """Uniform integer in [lo, hi] (inclusive)."""
    k = lo + int(rng_uniform(rng, b) * (hi - lo + 1))
    return min(k, hi)


# ----------------------------------------------------------------------------------------------- geometry
@njit(cache=True, _nrt=False)
def cell_value(grid, x, y):
    """Read a [x, y] grid at a position clipped into the map."""
    xi = min(max(int(round(x)), 0), grid.shape[0] - 1)
    yi = min(max(int(round(y)), 0), grid.shape[1] - 1)
    return grid[xi, yi]


@njit(cache=True, _nrt=False)
def detection_radius(W, beta, cv, speed):
    """r0 = 3 * (4 * beta * c_v * s + 1) with the reference's constants (§10)."""
    return W.det_gain * beta * cv * speed + W.det_offset


@njit(cache=True, _nrt=False)
def sighted(W, S, b, d, r0):
    """Whether a detector of outer radius r0 sees the evader at distance d: within r0 (deterministic), or with
    the reference's fall-off, certain within b = r0 / 3 and then with probability 1 - (d - b) / (2 b), one draw of
    the episode's stream per detector in the band (so seeds replay). A radius of 0 (the evader at rest, no
    constant term) sees nothing."""
    if not W.det_falloff:
        return d <= r0
    base = r0 / 3.0
    if base <= 0.0 or d > r0:
        return False
    if d < base:
        return True
    return rng_uniform(S.rng, b) < 1.0 - (d - base) / (2.0 * base)


@njit(cache=True, _nrt=False)
def _wrap(a):
    while a > math.pi:
        a -= 2.0 * math.pi
    while a < -math.pi:
        a += 2.0 * math.pi
    return a


@njit(cache=True, _nrt=False)
def _segment_hits_land(W, px, py, qx, qy):
    length = math.hypot(qx - px, qy - py)
    if W.land_distance[int(px), int(py)] > length + 1.0:
        return False
    n = int(math.ceil(length))
    for k in range(n + 1):
        s = k / n if n > 0 else 0.0
        if cell_value(W.land, px + s * (qx - px), py + s * (qy - py)) != 0:
            return True
    return False


@njit(cache=True, _nrt=False)
def move(W, px, py, dx, dy, speed, vmax, avoids_land):
    """One move (§3): circle deflection, land heading search, then round and clip.

    Returns the new cell, the undeflected step vector (what observations report) and whether land blocked or
    deflected the move.
    """
    step = min(speed, vmax)
    if step <= 0.0 or (dx == 0.0 and dy == 0.0):
        return px, py, 0.0, 0.0, False
    theta = math.atan2(dy, dx)
    vx = step * math.cos(theta)
    vy = step * math.sin(theta)
    for k in range(W.circles.shape[0] if W.circle_deflection else 0):
        mx, my = W.circles[k, 0], W.circles[k, 1]
        inner, outer = W.circles[k, 2], W.circles[k, 3]
        qx = px + step * math.cos(theta)
        qy = py + step * math.sin(theta)
        dq = math.hypot(qx - mx, qy - my)
        if dq >= outer:
            continue
        if dq < inner:
            theta = math.atan2(py - my, px - mx)
        elif (qx - px) * (mx - px) + (qy - py) * (my - py) > 0.0:
            base = math.atan2(my - py, mx - px)
            left = base + 0.5 * math.pi
            right = base - 0.5 * math.pi
            theta = left if abs(_wrap(left - theta)) <= abs(_wrap(right - theta)) else right
    if avoids_land and W.has_land:
        for j in range(13):  # 0, +15, -15, +30, -30, ..., +90, -90 degrees
            off = ((j + 1) // 2) * (math.pi / 12.0) * (1.0 if j % 2 == 1 else -1.0)
            th = theta + off
            qx = min(max(round(px + step * math.cos(th)), 0.0), W.width - 1.0)
            qy = min(max(round(py + step * math.sin(th)), 0.0), W.height - 1.0)
            if not _segment_hits_land(W, px, py, qx, qy):
                return qx, qy, vx, vy, j > 0
        return px, py, vx, vy, True
    nx = min(max(round(px + step * math.cos(theta)), 0.0), W.width - 1.0)
    ny = min(max(round(py + step * math.sin(theta)), 0.0), W.height - 1.0)
    return nx, ny, vx, vy, False


# ----------------------------------------------------------------------------------------------- heuristic
@njit(cache=True, _nrt=False)
def target_clear(W, H, avoids_land, gx, gy):
    if gx < 0.0 or gy < 0.0 or gx > W.width - 1.0 or gy > W.height - 1.0:
        return False
    for k in range(W.circles.shape[0]):
        if math.hypot(gx - W.circles[k, 0], gy - W.circles[k, 1]) <= W.circles[k, 4]:
            return False
    return not (avoids_land and W.has_land and W.land_distance[int(gx), int(gy)] <= H.land_margin)


@njit(cache=True, _nrt=False)
def random_destination(W, P, S, b, u):
    """A uniform cell the unit may head for: off the blocked mask unless the type goes anywhere."""
    x = 0
    y = 0
    for _ in range(100000):
        x = rng_int(S.rng, b, 0, int(W.width) - 1)
        y = rng_int(S.rng, b, 0, int(W.height) - 1)
        if P.dest_anywhere[u] or W.blocked[x, y] == 0:
            break
    return float(x), float(y)


@njit(cache=True, _nrt=False)
def _push(S, b, u, kind, ax, ay, n_fast, slow):
    pos = S.q_head[b, u] + S.q_len[b, u]
    if pos >= QUEUE_CAPACITY:
        return
    S.q_kind[b, u, pos] = kind
    S.q_a[b, u, pos, 0] = ax
    S.q_a[b, u, pos, 1] = ay
    S.q_fast[b, u, pos] = n_fast
    S.q_slow[b, u, pos] = slow
    S.q_len[b, u] += 1


@njit(cache=True, _nrt=False)
def _pop(S, b, u):
    S.q_head[b, u] += 1
    S.q_len[b, u] -= 1
    if S.q_len[b, u] <= 0:
        S.q_len[b, u] = 0
        S.q_head[b, u] = 0


@njit(cache=True, _nrt=False)
def clear_queue(S, b, u):
    S.q_head[b, u] = 0
    S.q_len[b, u] = 0


@njit(cache=True, _nrt=False)
def push_goto(W, P, H, S, b, u, gx, gy, kind):
    """Queue an 'l' (or 'ls') leg; a target off the map, near an obstacle or (for boats) near land is re-drawn
    uniformly in the box g +- redraw_box until clear (§11)."""
    avoids = P.avoids_land[u] != 0
    if not target_clear(W, H, avoids, gx, gy):
        ok = False
        box = H.redraw_box
        cx = int(round(gx))
        cy = int(round(gy))
        for _ in range(1000):
            nx = float(rng_int(S.rng, b, cx - box, cx + box))
            ny = float(rng_int(S.rng, b, cy - box, cy + box))
            if target_clear(W, H, avoids, nx, ny):
                gx, gy, ok = nx, ny, True
                break
        if not ok:  # [O] bounded: fall back to a random destination
            gx, gy = random_destination(W, P, S, b, u)
    _push(S, b, u, kind, gx, gy, 0.0, 0.0)


@njit(cache=True, _nrt=False)
def push_random_goto(W, P, H, S, b, u):
    gx, gy = random_destination(W, P, S, b, u)
    push_goto(W, P, H, S, b, u, gx, gy, LEG_GOTO)


@njit(cache=True, _nrt=False)
def plan_spiral(W, P, H, S, b, u, x0, y0):
    """Spiral search anchored at (x0, y0): 14 corners of side 44 * k (§11)."""
    if W.circles.shape[0] > 0:
        far = math.hypot(x0 - W.circles[0, 0], y0 - W.circles[0, 1]) >= W.circles[0, 5]
        # [Q] the reference leaves for a random destination when FAR from the mountain (intended: near).
        if far == H.inverted_spiral:
            push_random_goto(W, P, H, S, b, u)
    wx, wy = x0, y0
    for i in range(H.spiral_corners):
        k = i // 2 + 1
        d = i % 4
        step = H.spiral_unit * k
        if d == 0:
            wx += step
        elif d == 1:
            wy += step
        elif d == 2:
            wx -= step
        else:
            wy -= step
        if wx < 0.0 or wy < 0.0 or wx > W.width - 1.0 or wy > W.height - 1.0:
            break
        push_goto(W, P, H, S, b, u, wx, wy, LEG_SPIRAL)


@njit(cache=True, _nrt=False)
def _n_fast(q):
    return q - 1.0 if q > 1.0 else -1.0


@njit(cache=True, _nrt=False)
def plan_intercept(W, P, H, S, b, u, px, py, v, phi):
    """Replace unit u's queue by the intercept plan against an evader last seen at (px, py) moving at speed v
    along heading phi (§11)."""
    clear_queue(S, b, u)
    bx = S.pursuer_pos[b, u, 0]
    by = S.pursuer_pos[b, u, 1]
    vmax = P.max_speed[u]
    if v < 1e-6 or vmax <= 0.0 or math.hypot(bx - px, by - py) < vmax:
        push_goto(W, P, H, S, b, u, px, py, LEG_GOTO)
        return
    ux = math.cos(phi)
    uy = math.sin(phi)
    if abs(phi) < 1e-3:
        fx, fy = bx, py
    else:
        s = (bx - px) * ux + (by - py) * uy
        fx, fy = px + s * ux, py + s * uy
    fx = float(round(fx))
    fy = float(round(fy))
    # [Q] the reference tests only the x component of "F ahead of P"
    ahead = (fx - px) * ux > 0.0 if H.x_only_ahead else (fx - px) * ux + (fy - py) * uy > 0.0
    slow_ok = vmax - v > 1e-6
    if ahead:
        if fx < 0.0 or fy < 0.0 or fx > W.width - 1.0 or fy > W.height - 1.0:
            push_goto(W, P, H, S, b, u, min(max(fx, 0.0), W.width - 1.0), min(max(fy, 0.0), W.height - 1.0),
                      LEG_GOTO)
            return
        d_pf = math.hypot(px - fx, py - fy)
        t_e = d_pf / v
        t_b = math.hypot(bx - fx, by - fy) / vmax
        if t_e < t_b:
            n_fast = _n_fast((v * t_b - d_pf - H.chase_margin) / (vmax - v)) if slow_ok else -1.0
            dx, dy, slow = ux, uy, H.chase_speed
        else:
            n_fast = _n_fast((d_pf - v * t_b - H.meet_margin) / (vmax + v))
            dx, dy, slow = -ux, -uy, H.meet_speed
        if t_b != 0.0:
            push_goto(W, P, H, S, b, u, fx, fy, LEG_GOTO)
        _push(S, b, u, LEG_DIRECTION, dx, dy, n_fast, slow)
    else:
        d_bp = math.hypot(bx - px, by - py)
        n_fast = _n_fast((v * d_bp / vmax - H.chase_margin) / (vmax - v)) if slow_ok else -1.0
        push_goto(W, P, H, S, b, u, px, py, LEG_GOTO)
        _push(S, b, u, LEG_DIRECTION, ux, uy, n_fast, H.chase_speed)


@njit(cache=True, _nrt=False)
def replan_all(W, P, H, S, b):
    """On a new detection: point-wise on the first one ever, intercept from the last two afterwards."""
    px = S.hist[b, 1, 0]
    py = S.hist[b, 1, 1]
    for u in range(S.pursuer_pos.shape[1]):
        if S.hist_n[b] == 1:
            clear_queue(S, b, u)
            push_goto(W, P, H, S, b, u, px, py, LEG_GOTO)
        else:
            dx = px - S.hist[b, 0, 0]
            dy = py - S.hist[b, 0, 1]
            dt = max(S.hist[b, 1, 2] - S.hist[b, 0, 2], 1.0)
            plan_intercept(W, P, H, S, b, u, px, py, math.hypot(dx, dy) / dt, math.atan2(dy, dx))


@njit(cache=True, _nrt=False)
def leg_action(W, P, H, S, b, u):
    """The action (unit direction, speed) of unit u's head leg; pops finished legs (§11)."""
    px = S.pursuer_pos[b, u, 0]
    py = S.pursuer_pos[b, u, 1]
    vmax = P.max_speed[u]
    for _ in range(4):
        if S.q_len[b, u] == 0:
            push_random_goto(W, P, H, S, b, u)
        h = S.q_head[b, u]
        kind = S.q_kind[b, u, h]
        if kind == LEG_DIRECTION:
            if px <= vmax or py <= vmax or px >= W.width - 1.0 - vmax or py >= W.height - 1.0 - vmax:
                _pop(S, b, u)
                continue
            if S.q_fast[b, u, h] > 0.0:
                S.q_fast[b, u, h] -= 1.0
                speed = vmax
            else:
                speed = min(S.q_slow[b, u, h], vmax)
            return S.q_a[b, u, h, 0], S.q_a[b, u, h, 1], speed
        gx = S.q_a[b, u, h, 0]
        gy = S.q_a[b, u, h, 1]
        dist = math.hypot(gx - px, gy - py)
        if dist <= H.arrival_radius:
            _pop(S, b, u)
            if S.q_len[b, u] == 0:
                if kind == LEG_GOTO:
                    plan_spiral(W, P, H, S, b, u, px, py)
                else:
                    push_random_goto(W, P, H, S, b, u)
            return 0.0, 0.0, 0.0
        speed = min(dist, vmax)
        if kind == LEG_SPIRAL:
            speed = min(speed, H.spiral_speed_cap)
        return (gx - px) / dist, (gy - py) / dist, speed
    return 0.0, 0.0, 0.0


@njit(cache=True, _nrt=False)
def operating(P, u, t):
    period = P.battery[u] + P.recharge[u]
    return P.battery[u] <= 0 or (t % period) < P.battery[u]


# ----------------------------------------------------------------------------------------------- detection
@njit(cache=True, _nrt=False)
def detect(W, P, S, b, speed):
    """Detections of the evader from post-move positions at its commanded speed (§10); fills the flags, the
    pursuers' next observation (one step of latency) and the evader's own sightings (local view)."""
    ex = S.evader_pos[b, 0]
    ey = S.evader_pos[b, 1]
    cv_e = cell_value(W.visibility, ex, ey)
    seen = False
    cams = W.cameras  # hoisted: every attribute read of an array in a namedtuple costs a refcount pair
    cams_cv = W.camera_cv
    gain = W.det_gain * W.camera_beta * speed
    offset = W.det_offset
    at_detector = W.cv_at_detector
    falloff = W.det_falloff
    for c in range(cams.shape[0]):
        cv = cams_cv[c] if at_detector else cv_e
        r = gain * cv + offset
        dx = cams[c, 0] - ex
        dy = cams[c, 1] - ey
        d2 = dx * dx + dy * dy
        if d2 > r * r:  # the common case, without a square root
            continue
        if not falloff or sighted(W, S, b, math.sqrt(d2), r):
            seen = True
            break
    if W.start_camera and not seen:
        cv = S.start_camera_cv[b] if W.cv_at_detector else cv_e
        r = detection_radius(W, W.camera_beta, cv, speed)
        dx = S.start_camera[b, 0] - ex
        dy = S.start_camera[b, 1] - ey
        d2 = dx * dx + dy * dy
        seen = d2 <= r * r and (not falloff or sighted(W, S, b, math.sqrt(d2), r))
    S.detected_camera[b] = seen
    hs = False
    closest = np.inf
    for u in range(S.pursuer_pos.shape[1]):
        bx = S.pursuer_pos[b, u, 0]
        by = S.pursuer_pos[b, u, 1]
        d = math.hypot(bx - ex, by - ey)
        closest = min(closest, d)
        det = False
        radius = 0.0
        if P.detects_recharging[u] or operating(P, u, S.t[b]):
            cv = cell_value(W.visibility, bx, by) if W.cv_at_detector else cv_e
            radius = detection_radius(W, P.beta[u], cv, speed)
            det = sighted(W, S, b, d, radius)
        S.detected_pursuer[b, u] = det
        S.pursuer_radius[b, u] = radius  # what a replay draws: this step's detection radius (0: not looking)
        hs = hs or det
        S.evader_sees[b, u] = d <= W.det_gain * (P.evader_beta[u] * cv_e * P.evader_speed[u] + W.local_eta)
    S.detected_hs[b] = hs
    S.closest[b] = closest
    S.pobs_has[b] = seen or hs
    if seen or hs:
        S.pobs[b, 0] = ex
        S.pobs[b, 1] = ey
        S.pobs_t[b] = S.t[b]


# ----------------------------------------------------------------------------------------------- observation
@njit(cache=True, _nrt=False)
def build_obs(W, P, S, b):
    """The evader's observation (§12); layout in sim.engine.layout."""
    o = S.obs[b]
    ex = S.evader_pos[b, 0]
    ey = S.evader_pos[b, 1]
    sx = W.obs_scale[0]
    sy = W.obs_scale[1]
    i = 0
    o[i] = S.t[b] / W.horizon
    i += 1
    for c in range(W.known_cameras.shape[0]):
        o[i] = W.known_cameras[c, 0] / sx
        o[i + 1] = W.known_cameras[c, 1] / sy
        i += 2
    for h in range(S.hideouts.shape[1]):
        o[i] = S.hideout_known[b, h]
        o[i + 1] = (S.hideouts[b, h, 0] - ex) / sx
        o[i + 2] = (S.hideouts[b, h, 1] - ey) / sy
        i += 3
    for k in range(W.circles.shape[0]):
        o[i] = (W.circles[k, 0] - ex) / sx
        o[i + 1] = (W.circles[k, 1] - ey) / sy
        i += 2
    o[i] = ex / sx
    o[i + 1] = ey / sy
    o[i + 2] = S.last_action[b, 0] / W.evader_speed
    o[i + 3] = S.last_action[b, 1] / math.pi
    i += 4
    for u in range(S.pursuer_pos.shape[1]):
        if W.local_view and not S.evader_sees[b, u]:
            o[i] = -1.0
            o[i + 1] = -1.0
            o[i + 2] = -1.0
            o[i + 3] = -1.0
        else:
            o[i] = (S.pursuer_pos[b, u, 0] - ex) / sx
            o[i + 1] = (S.pursuer_pos[b, u, 1] - ey) / sy
            o[i + 2] = S.pursuer_vel[b, u, 0] / sx
            o[i + 3] = S.pursuer_vel[b, u, 1] / sy
        i += 4
    if W.with_waypoints:
        k = S.wp_index[b]
        o[i] = (S.waypoints[b, k, 0] - ex) / sx
        o[i + 1] = (S.waypoints[b, k, 1] - ey) / sy
        i += 2
    o[i] = cell_value(W.visibility, ex, ey)
    i += 1
    for r in range(W.land_rays):
        o[i] = _land_ray(W, ex, ey, 2.0 * math.pi * r / W.land_rays) / W.land_ray_cap
        i += 1


@njit(cache=True, _nrt=False)
def _land_ray(W, x, y, angle):
    """Distance to the first land cell along a heading, capped; sphere-traced on the distance field."""
    cx = math.cos(angle)
    cy = math.sin(angle)
    dist = 0.0
    while dist < W.land_ray_cap:
        qx = x + dist * cx
        qy = y + dist * cy
        if qx < 0.0 or qy < 0.0 or qx > W.width - 1.0 or qy > W.height - 1.0:
            return W.land_ray_cap
        d = cell_value(W.land_distance, qx, qy)
        if d < 1.0:
            return dist
        dist += max(d - 1.0, 1.0)
    return W.land_ray_cap


# ----------------------------------------------------------------------------------------------- reset / step
@njit(cache=True, _nrt=False)
def _draw_hideouts(S, b, first, candidates, count, known):
    """Draw ``count`` distinct candidates uniformly (by rejection; no allocation) into slots first.."""
    n = candidates.shape[0]
    for j in range(count):
        while True:
            r = rng_int(S.rng, b, 0, n - 1)
            fresh = True
            for k in range(j):
                if S.hideouts[b, first + k, 0] == candidates[r, 0] and S.hideouts[b, first + k, 1] == candidates[r, 1]:
                    fresh = False
            if fresh:
                break
        S.hideouts[b, first + j, 0] = candidates[r, 0]
        S.hideouts[b, first + j, 1] = candidates[r, 1]
        S.hideout_known[b, first + j] = known


@njit(cache=True, _nrt=False)
def _reset_one(W, P, H, S, b, starts, targets, i):
    """One episode afresh from its stream; with ``starts`` (non-empty), its start and hideouts are row ``i`` of
    ``starts`` and ``targets`` instead of the drawn ones. The draws are made either way, and the placement comes
    before the pursuers spawn, so a placed episode's pursuers act on its placed hideouts."""
    rng = S.rng
    S.t[b] = 0
    S.done[b] = False
    S.latch[b] = False
    S.success[b] = False
    S.captured[b] = False
    S.reached[b] = -1
    S.detections[b] = 0
    S.closest_sum[b] = 0.0
    S.score[b] = 0.0
    S.reward[b] = 0.0
    S.land_hit[b] = False
    if W.spawn_cells.shape[0] > 0:  # a polygon region, or a box cut by obstacles: one draw among its free cells
        k = rng_int(rng, b, 0, W.spawn_cells.shape[0] - 1)
        S.evader_pos[b, 0] = float(W.spawn_cells[k, 0])
        S.evader_pos[b, 1] = float(W.spawn_cells[k, 1])
    else:
        S.evader_pos[b, 0] = float(rng_int(rng, b, W.spawn_box[0], W.spawn_box[1]))
        S.evader_pos[b, 1] = float(rng_int(rng, b, W.spawn_box[2], W.spawn_box[3]))
    S.last_action[b, 0] = 0.0
    S.last_action[b, 1] = 0.0
    # Hideouts: draw without replacement, known first (§7).
    _draw_hideouts(S, b, 0, W.known_hideouts, W.n_known_drawn, 1.0)
    _draw_hideouts(S, b, W.n_known_drawn, W.unknown_hideouts, W.n_unknown_drawn, 0.0)
    if starts.shape[0] > 0:
        S.evader_pos[b, 0] = starts[i, 0]
        S.evader_pos[b, 1] = starts[i, 1]
        for h in range(S.hideouts.shape[1]):
            S.hideouts[b, h, 0] = targets[i, h, 0]
            S.hideouts[b, h, 1] = targets[i, h, 1]
    for u in range(S.pursuer_pos.shape[1]):
        if P.spawn_anywhere[u]:
            S.pursuer_pos[b, u, 0] = float(rng_int(rng, b, 0, int(W.width) - 1))
            S.pursuer_pos[b, u, 1] = float(rng_int(rng, b, 0, int(W.height) - 1))
        else:
            x, y = random_destination(W, P, S, b, u)
            S.pursuer_pos[b, u, 0] = x
            S.pursuer_pos[b, u, 1] = y
        S.pursuer_vel[b, u, 0] = 0.0
        S.pursuer_vel[b, u, 1] = 0.0
        clear_queue(S, b, u)
        push_random_goto(W, P, H, S, b, u)
    S.start_camera[b, 0] = S.evader_pos[b, 0]
    S.start_camera[b, 1] = S.evader_pos[b, 1]
    S.start_camera_cv[b] = cell_value(W.visibility, S.evader_pos[b, 0], S.evader_pos[b, 1])
    S.hist_n[b] = 0
    S.wp_index[b] = 1
    S.visited[b] = False
    _visit_rendezvous(W, S, b)  # a start inside a rendezvous disc is a visit (never in Narco: the points are far)
    detect(W, P, S, b, 0.0)  # §5: at t = 0 with speed 0, so the start camera sees the evader
    build_obs(W, P, S, b)


@njit(cache=True, _nrt=False)
def _near_hideout(S, b, radius):
    best = -1
    best_d = np.inf
    for h in range(S.hideouts.shape[1]):
        d = math.hypot(S.hideouts[b, h, 0] - S.evader_pos[b, 0], S.hideouts[b, h, 1] - S.evader_pos[b, 1])
        if d <= radius and d < best_d:
            best, best_d = h, d
    return best


@njit(cache=True, _nrt=False)
def _visit_rendezvous(W, S, b):
    """Mark the episode's rendezvous as visited when the evader is within the radius of a rendezvous point."""
    ex = S.evader_pos[b, 0]
    ey = S.evader_pos[b, 1]
    for k in range(W.rendezvous.shape[0]):
        if math.hypot(W.rendezvous[k, 0] - ex, W.rendezvous[k, 1] - ey) <= W.rendezvous_radius:
            S.visited[b] = True


@njit(cache=True, _nrt=False)
def _step_one(W, P, H, R, S, b, speed, heading, reward_kind, distance_coef):
    if S.done[b]:
        S.reward[b] = 0.0
        return
    # 1. time
    S.t[b] += 1
    t = S.t[b]
    # 2. evader
    speed = min(speed, W.evader_speed)
    ex, ey = S.evader_pos[b, 0], S.evader_pos[b, 1]
    nx, ny, _, _, hit = move(W, ex, ey, math.cos(heading), math.sin(heading), speed, W.evader_speed,
                             W.evader_avoids_land)
    S.evader_pos[b, 0] = nx
    S.evader_pos[b, 1] = ny
    S.last_action[b, 0] = speed
    S.last_action[b, 1] = heading
    S.land_hit[b] = hit
    # 3. pursuers act on last step's observation (one step of latency), or on this one's with the quirk off
    if not W.latency:
        detect(W, P, S, b, speed)
    if S.pobs_has[b]:
        S.hist[b, 0, 0] = S.hist[b, 1, 0]
        S.hist[b, 0, 1] = S.hist[b, 1, 1]
        S.hist[b, 0, 2] = S.hist[b, 1, 2]
        S.hist[b, 1, 0] = S.pobs[b, 0]
        S.hist[b, 1, 1] = S.pobs[b, 1]
        S.hist[b, 1, 2] = float(S.pobs_t[b])
        S.hist_n[b] += 1
        replan_all(W, P, H, S, b)
    for u in range(S.pursuer_pos.shape[1]):
        dx, dy, sp = leg_action(W, P, H, S, b, u)
        if not operating(P, u, t):
            sp = 0.0
        bx, by, vx, vy, _ = move(W, S.pursuer_pos[b, u, 0], S.pursuer_pos[b, u, 1], dx, dy, sp, P.max_speed[u],
                                 P.avoids_land[u] != 0)
        S.pursuer_pos[b, u, 0] = bx
        S.pursuer_pos[b, u, 1] = by
        S.pursuer_vel[b, u, 0] = vx
        S.pursuer_vel[b, u, 1] = vy
    # 4. termination. With rendezvous points a hideout does not count (no latch, no success, no goal bonus) until
    # one was visited; the visit is checked first, so the step that reaches a point already counts as after it.
    near = _near_hideout(S, b, W.reach_radius)
    if W.rendezvous.shape[0] > 0:
        _visit_rendezvous(W, S, b)
        if not S.visited[b]:
            near = -1
    terminated = False
    if near >= 0:
        if S.latch[b] or not W.hideout_latch:
            terminated = True
            S.success[b] = True
            S.reached[b] = near
        S.latch[b] = True
    if not terminated and W.capture_radius > 0.0:
        for u in range(S.pursuer_pos.shape[1]):
            if P.can_capture[u] and math.hypot(S.pursuer_pos[b, u, 0] - nx,
                                                S.pursuer_pos[b, u, 1] - ny) <= W.capture_radius:
                terminated = True
                S.captured[b] = True
    truncated = (not terminated) and t >= W.horizon
    final = terminated or truncated
    # 5. detections
    detect(W, P, S, b, speed)
    # 6. observation, reward, metrics
    build_obs(W, P, S, b)
    r = 0.0
    hs = S.detected_hs[b] and not final  # the final step's detection never counts (§15)
    if W.with_waypoints:
        k = S.wp_index[b]
        d_wp = math.hypot(S.waypoints[b, k, 0] - nx, S.waypoints[b, k, 1] - ny)
        reached_wp = d_wp <= R.waypoint_threshold
    else:
        d_wp = 0.0
        reached_wp = False
    if reward_kind == REWARD_RL:
        if near >= 0 and (R.bonus_every_near or terminated):
            r += R.goal_bonus
        for k in range(W.circles.shape[0]):
            if math.hypot(nx - W.circles[k, 0], ny - W.circles[k, 1]) <= W.circles[k, 6]:
                r -= R.obstacle_penalty
        if hit:
            r -= R.land_penalty
        if truncated:
            r -= R.timeout_penalty
    elif reward_kind == REWARD_PIECE and W.with_waypoints:
        if reached_wp:
            r += R.waypoint_reward
        else:
            r -= R.distance_scale * distance_coef * d_wp / R.distance_norm
    if hs:
        if reward_kind != REWARD_NONE:
            r -= R.detection_penalty
        S.detections[b] += 1
    if not final:
        S.closest_sum[b] += S.closest[b]
    S.reward[b] = r
    if final:
        S.done[b] = True
        S.terminated[b] = terminated
        S.truncated[b] = truncated
        S.score[b] = (50.0 if S.success[b] else -50.0) - S.detections[b]
    else:
        S.score[b] = -float(S.detections[b])
    if reached_wp:  # advance after the observation so it still shows the reached waypoint (§14)
        S.wp_index[b] = min(S.wp_index[b] + 1, S.waypoints.shape[1] - 1)


@njit(cache=True, _nrt=False)
def _reset_block(W, P, H, S, idx, seeds, starts, targets, k, blocks):
    n = idx.shape[0]
    for i in range(k * n // blocks, (k + 1) * n // blocks):
        b = idx[i]
        S.rng[b] = seeds[i]
        S.terminated[b] = False
        S.truncated[b] = False
        _reset_one(W, P, H, S, b, starts, targets, i)


@njit(cache=True, _nrt=False)
def _step_block(W, P, H, R, S, actions, reward_kind, distance_coef, k, blocks):
    n = actions.shape[0]
    for b in range(k * n // blocks, (k + 1) * n // blocks):
        S.terminated[b] = False
        S.truncated[b] = False
        _step_one(W, P, H, R, S, b, actions[b, 0], actions[b, 1], reward_kind, distance_coef)


# No NRT anywhere: the kernels allocate nothing, and without it numba emits no reference counting for the arrays
# read out of the namedtuples (measured: about 10x faster per episode, and the only way two threads scale).
# The batch loops run contiguous blocks of episodes per task (interleaved episodes on two threads write the same
# cache lines). The serial and the parallel loop are two functions, not one function jitted twice: numba's on-disk
# cache keys an entry by function and signature, not by the ``parallel`` flag, so one function jitted both ways
# loads whichever variant was cached first. And the prange body only calls a jitted function: with numba 0.68,
# parfor lowering dropped stores made through the state namedtuple directly in the loop body (the serial and
# the parallel kernels then disagreed on 29 state arrays; tests/test_engine.py checks they agree bit for bit).
@njit(cache=True, _nrt=False)
def reset_serial(W, P, H, S, idx, seeds, starts, targets):
    blocks = min(idx.shape[0], 16)
    for k in range(blocks):
        _reset_block(W, P, H, S, idx, seeds, starts, targets, k, blocks)


@njit(cache=True, parallel=True, _nrt=False)
def reset_parallel(W, P, H, S, idx, seeds, starts, targets):
    blocks = min(idx.shape[0], 16)
    for k in prange(blocks):
        _reset_block(W, P, H, S, idx, seeds, starts, targets, k, blocks)


@njit(cache=True, _nrt=False)
def step_serial(W, P, H, R, S, actions, reward_kind, distance_coef):
    blocks = min(actions.shape[0], 16)
    for k in range(blocks):
        _step_block(W, P, H, R, S, actions, reward_kind, distance_coef, k, blocks)


@njit(cache=True, parallel=True, _nrt=False)
def step_parallel(W, P, H, R, S, actions, reward_kind, distance_coef):
    blocks = min(actions.shape[0], 16)
    for k in prange(blocks):
        _step_block(W, P, H, R, S, actions, reward_kind, distance_coef, k, blocks)


@njit(cache=True, _nrt=False)
def refresh_obs(W, P, S, idx):
    for i in range(idx.shape[0]):
        build_obs(W, P, S, idx[i])
