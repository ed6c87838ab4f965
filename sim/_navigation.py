"""Chapter 5's navigation-function law with bodies: collision sets, goals and one step's flow.

The law is u_i = -alpha grad phi_i [5.7] with phi_i = gamma_i / (gamma_i^k + beta_i)^(1/k)
[5.3] (:func:`sim._control.navigation_gradient`). Readings taken here:

- **Bodies** (docs/model.md A12): distances are measured from the bodies, configuration-space style.
  The collision set [5.1] and beta_il [5.6] use the gap ||p_i - p_l|| - r_i - r_l to another
  agent and dist(p_i, O) - r_i to an obstacle (its nearest point; docs/model.md 5), i.e. the other
  bodies and the obstacles inflated by agent i's radius r_i.
- **Goal**: a navigation function needs its goal in the free space. The goal of [5.4] is the
  centroid C_i, or where C_i lies within r_i + R_col / 4 of an obstacle (the centroid of a
  cell wrapped around an obstacle lies inside it) or within r_i + r_l + R_col / 12 of
  another agent l, the nearest point of agent i's configuration space with those
  clearances. Why R_col / 4: along the way in to a goal at gap g from an obstacle, phi_i
  [5.3] falls towards the goal only while |p_i - goal| s < 2k, s = d ln(beta) / d(gap)
  [5.6]; with k = 1 and g < 0.19 R_col there is a band where it does not, i.e. a local
  minimum of phi_i short of the goal, where an agent coming from afar stops. R_col / 12,
  the length scale of [5.6], only keeps goals out of the other bodies (they move).
- **Time**: the source's law is continuous; each agent knows its own position at all times
  and hears the others once per step. Over one engine step the velocity-commanded agent
  follows the flow p' = sat(-alpha grad phi_i(p)) with its goal and the other agents held at
  their values of t_k (obstacles exact), in sub-steps (:func:`navigation_commands`). A
  zero-order hold of the command at dt instead chatters wherever beta is small at the goal:
  near the goal phi_i ~ gamma_i / beta_i^(1/k), whose stiffness 2 alpha / beta_i^(1/k)
  exceeds the 2 / dt an explicit step tolerates once beta_i < alpha dt (k = 1), e.g. with a
  neighbour's body closer than R_col / 2 (ch5-s2: beta ~ 1e-3 among five neighbours).
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree

from ._control import navigation_gradient
from ._field import Field
from ._vehicles import clip_norm

__all__ = ["MAX_SUBSTEPS", "collision_sets", "navigation_commands", "navigation_goal"]

#: a guard on the flow's sub-steps in one engine step (a step takes at most about
#: v_max dt / (R_col / 24) + 1 of them: 4 in ch5's presets; 2.2 on average in ch5-s2)
MAX_SUBSTEPS = 1000


def collision_sets(field: Field, p: np.ndarray, radius: np.ndarray, r_col: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """[5.1] from the bodies: the agents and obstacles within R_col of agent i's body.

    p ``(N, 2)`` m, radius ``(N,)`` m. Returns ``(owner, point, offset, obstacle)`` per
    member ``(P,)``: ``point (P, 2)`` is in agent ``owner``'s set with the gap
    ``||p_owner - point|| - offset`` (offset r_i + r_l for agent l, r_i for the nearest point
    of an obstacle); ``obstacle`` the obstacle's index, -1 for an agent.
    """
    pairs = cKDTree(p).query_pairs(r_col + 2.0 * float(radius.max(initial=0.0)),
                                   output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    body = radius[i] + radius[j]
    near = np.linalg.norm(p[i] - p[j], axis=1) - body <= r_col
    i, j, body = i[near], j[near], body[near]
    owner, pts, offset = [i, j], [p[j], p[i]], [body, body]
    obstacle = [np.full(2 * len(i), -1)]
    if field.has_obstacles:
        dist, nearest = field.obstacle_distances(p)
        k, a = np.nonzero(dist - radius[None, :] <= r_col)
        owner.append(a)
        pts.append(nearest[k, a])
        offset.append(radius[a])
        obstacle.append(k)
    return (np.concatenate(owner).astype(np.int64), np.concatenate(pts).reshape(-1, 2),
            np.concatenate(offset), np.concatenate(obstacle).astype(np.int64))


def navigation_goal(field: Field, centroid: np.ndarray, p: np.ndarray, radius: np.ndarray,
                    r_col: float) -> np.ndarray:
    """The goal of [5.4] per agent ``(N, 2)`` m: the centroid, or where it is closer than
    r_i + R_col / 4 to an obstacle or than r_i + r_l + R_col / 12 to another agent l (at
    p_l), the nearest point of agent i's configuration space that keeps those clearances."""
    margin = r_col / 4.0
    goal = field.free_points(centroid, radius + margin)
    # the pairs (agent i's goal, another agent l) closer than r_i + r_l + R_col / 12, from a
    # k-d tree (a little wider, then the same test as on all pairs)
    most = 2.0 * float(radius.max(initial=0.0)) + r_col / 12.0
    pairs = cKDTree(goal).sparse_distance_matrix(cKDTree(p), most * (1.0 + 1e-9) + 1e-12,
                                                 output_type="ndarray")
    order = np.lexsort((pairs["j"], pairs["i"]))
    i, j = pairs["i"][order].astype(np.int64), pairs["j"][order].astype(np.int64)
    reach = radius[i] + radius[j] + r_col / 12.0
    near = (i != j) & (np.linalg.norm(goal[i] - p[j], axis=1) < reach)
    i, j, reach = i[near], j[near], reach[near]
    for a in np.unique(i):  # (i sorted: agent a's rows are one run)
        lo, hi = np.searchsorted(i, [a, a + 1])
        others = shapely.union_all([shapely.Point(p[b]).buffer(rb, quad_segs=16)
                                    for b, rb in zip(j[lo:hi], reach[lo:hi], strict=True)])
        free = field.free_space(float(radius[a] + margin)).difference(others)
        if not free.is_empty:
            line = shapely.shortest_line(free, shapely.Point(goal[a]))
            goal[a] = shapely.get_coordinates(line)[0]
    return goal


def navigation_commands(field: Field, p: np.ndarray, centroid: np.ndarray,
                        radius: np.ndarray, alpha: np.ndarray, v_max: np.ndarray,
                        r_col: float, k: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The navigation law [5.7] at t_k and its mean over one step's flow.

    p, centroid ``(N, 2)`` m; radius, alpha (the gain of [5.7]), v_max (m/s) ``(N,)``.
    Returns ``(v0, v_step)``, both ``(N, 2)`` m/s: ``v0 = sat(-alpha grad phi(p))`` (the
    reference an acceleration-commanded agent tracks) and ``v_step``, the mean velocity of
    the flow p' = sat_{v_max}(-alpha grad phi(p)) over ``dt`` s with the goals and the
    other agents held (the command of a velocity-commanded agent: it ends where the flow
    ends).

    The flow is stiff near a goal: there phi ~ gamma / beta^(1/k), so the pull has the
    rate K_i = 2 alpha beta_i / s_i^(1 + 1/k) (s_i = gamma_i^k + beta_i), 2 alpha / beta_i^(1/k)
    at the goal, and beta [5.5], a product over the collision set, is ~1e-3 for an agent
    among five neighbours. Each sub-step is an exponential Euler step for that rate,
    p += v (1 - exp(-K h)) / K (exact for the goal's quadratic pull, stable for any h), with
    h the rest of the step or shorter, so that an agent with a non-empty collision set
    moves at most R_col / 24 (half the length scale of [5.6]).
    """
    goal = navigation_goal(field, centroid, p, radius, r_col)
    owner, pts, offset, obstacle = collision_sets(field, p, radius, r_col)
    on_obstacle = np.flatnonzero(obstacle >= 0)
    crowded = np.bincount(owner, minlength=len(p)) > 0
    edges = [(a, np.roll(a, -1, axis=0) - a) for a in field.obstacle_vertices]
    step_len = r_col / 24.0

    def velocity(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        for kk, (a, e) in enumerate(edges):  # obstacles are exact: nearest points follow
            rows = on_obstacle[obstacle[on_obstacle] == kk]
            if rows.size:
                x = q[owner[rows]]
                t = np.einsum("pej,ej->pe", x[:, None] - a[None], e) / np.sum(e * e, axis=1)
                cand = a[None] + np.clip(t, 0.0, 1.0)[..., None] * e[None]
                best = np.argmin(np.sum((x[:, None] - cand) ** 2, axis=2), axis=1)
                pts[rows] = cand[np.arange(rows.size), best]
        grad, _, beta = navigation_gradient(q, goal, owner, pts, r_col, k, offset)
        s = np.sum((q - goal) ** 2, axis=1) ** k + beta
        return clip_norm(-alpha[:, None] * grad, v_max), 2.0 * alpha * beta / s ** (1 + 1 / k)

    v0, rate = velocity(p)
    v, q, t = v0, p.copy(), 0.0
    for _ in range(MAX_SUBSTEPS):
        h = dt - t
        speed = np.linalg.norm(v, axis=1)
        far = crowded & (speed > step_len * rate)  # could move more than step_len in h
        if far.any():  # largest h with |v| (1 - exp(-K h)) / K <= step_len
            x = step_len * rate[far] / speed[far]
            h = min(h, float(np.min(np.where(x > 1e-9, -np.log1p(-x) / np.where(
                x > 1e-9, rate[far], 1.0), step_len / speed[far]))))
        kh = rate * h
        gain = np.where(kh > 1e-9, -np.expm1(-kh) / np.where(kh > 1e-9, rate, 1.0), h)
        q = q + v * gain[:, None]
        t += h
        if t >= dt * (1.0 - 1e-9):
            break
        v, rate = velocity(q)
    return v0, (q - p) / dt
