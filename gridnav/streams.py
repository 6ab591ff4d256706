"""The first spawn-key words of gridnav's random streams, in one place so that none collide.

A dataset run's stream is ``SeedSequence(seed, spawn_key=(r,))``; every other stream has a
two-word key ``(STREAM, i)`` with one of these words first, so no two kinds of draw share a
stream (docs/design.md, Seeding). Each is four ASCII letters read as an integer.
"""

EVAL_STREAM = 0x6576616C
"""\"eval\": evaluation world i (gridnav.evaluate.eval_rng)."""
ENV_STREAM = 0x656E7673
"""\"envs\": the Gymnasium environments' worlds (gridnav.envs.worlds)."""
NOISE_STREAM = 0x6E6F6973
"""\"nois\": the physics backend's sensor and actuation noise of evaluation world i
(physics.world.noise_streams)."""
ACTUATION_STREAM = 0x616374
"""\"act\": the actuation noise of the fidelity study's replays (gridnav.experiments.fidelity)."""

MINARI_STREAM = 0x6D696E61
"""\"mina\": the reset seed of episode i of a Minari export (gridnav.minari_data.episode_seed)."""

STREAMS = {"eval": EVAL_STREAM, "envs": ENV_STREAM, "nois": NOISE_STREAM, "act": ACTUATION_STREAM,
           "mina": MINARI_STREAM}
