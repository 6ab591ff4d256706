"""The reward of one step of the 8-move environments, in one place: GridNavEnv and
PhysicsNavEnv call it through :func:`gridnav.envs.grid_env.step_reward`, the vector
environment's kernel directly (numba), so every env gives the same float."""

from numba import njit


@njit(cache=True, inline="always")
def reward(step_cost, length, collision_penalty, collision, arrival_reward, success,
           shaping, gamma, scale, terminated, d_before, d_after):
    """``-step_cost * length`` (world units of the attempted move), ``-collision_penalty`` on a
    collision, ``+arrival_reward`` on the goal, and with ``shaping`` the potential-based term
    ``gamma * phi(after) - phi(before)``, phi = ``-scale * cost-to-go`` (0 once terminated)."""
    r = 0.0 - step_cost * length
    if collision:
        r -= collision_penalty
    if success:
        r += arrival_reward
    if shaping:
        phi_after = 0.0 if terminated else -scale * d_after
        r += gamma * phi_after - (-scale * d_before)
    return r
