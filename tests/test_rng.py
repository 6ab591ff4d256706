"""The numba PCG64 port of gridnav._rng: literal draws (so a NumPy release that changed its
SeedSequence or PCG64 shows which side moved) and word-for-word agreement with NumPy.

If ``test_port_*`` pass and ``test_numpy_*`` fail, NumPy changed; if the reverse, the port did.
"""

import numpy as np
import pytest

from gridnav._rng import child_state, fill_random, pcg64_seeded

pytestmark = pytest.mark.golden

DRAWS = {
    (0, 0): [
        0.9429375528828794, 0.3163371523854981, 0.7223425886498254, 0.12560308543269327,
        0.42297636251497006, 0.6480380975872828, 0.05667724203060187, 0.8189170364051791,
        0.26869672058841676, 0.6792473568670983, 0.8546757368900625, 0.08997409564857906,
        0.9108652081547325, 0.9212915310688321, 0.1166438602320764, 0.5087495592997866,
        0.6683727641332018, 0.007014585236074677, 0.44355715341808544, 0.46646793275732523,
    ],
    (1, 5): [
        0.2829750553411281, 0.27989764778648074, 0.43364314770810697, 0.11699976600829476,
        0.5601889942209625, 0.7991100176438736, 0.7710210168135422, 0.7478101888015812,
        0.7636840627996386, 0.7177522042683931, 0.045438923383893104, 0.9410917508911226,
        0.5304470179956213, 0.27261223817697333, 0.7698232598073246, 0.9024851572964966,
        0.9676982376703968, 0.8672673208346438, 0.057667003327429245, 0.5092434133401025,
    ],
    (12345, 77): [
        0.469681168727648, 0.07455797854790736, 0.07556216269975147, 0.03226419204468611,
        0.265527053246579, 0.43210135097219027, 0.09003933851561097, 0.051159127340471344,
        0.42409730567155035, 0.4029356922770704, 0.8273413250882332, 0.4345043398812396,
        0.608231430202918, 0.5165976505361546, 0.6560198224073515, 0.8421593412352972,
        0.7328589222310339, 0.08203575628401538, 0.32951958959306915, 0.7511692331613722,
    ],
    (2**63 - 1, 2**40): [
        0.053323349073435056, 0.08324536460855003, 0.6005779862453281, 0.8983543296450103,
        0.3592043269553846, 0.992067801171963, 0.505561750909627, 0.8747054225264247,
        0.14900815137296186, 0.2181982637911153, 0.11514455961304138, 0.1104540126458965,
        0.8401072131195361, 0.2731913586800372, 0.9084477051120885, 0.2555413377517032,
        0.9968462013248125, 0.9660772762162811, 0.7443210965879669, 0.21423867853199674,
    ],
}
"""First 20 ``random()`` draws of run ``run_id``'s stream, keyed (seed, run_id)."""

CHILD_STATE = {
    (0, 0): [0x784dfb2cdff7b411, 0xca65717f56cf8f57, 0x66ba395b9bb52223, 0x6f9b32110fe1e0a9],
    (1, 5): [0x51c6447e1ca395a4, 0xbb40da0af332e1dc, 0x6435f43d5b572910, 0x52437f59f2296db7],
    (12345, 77): [0x93e9b198ec8db005, 0xf30d387a1eb08fed, 0x629db8cc11cb40b3, 0xafa81ed8346cd1b],
    (2**63 - 1, 2**40): [0x84058d5ca8ae8a7a, 0xe323f4f1c4c9bae3, 0xa965027c37187e3c, 0x1fa81f8a35b142ab],
}
"""``SeedSequence(seed, spawn_key=(run_id,)).generate_state(4, uint64)``."""

PCG64_STATE = {
    (0, 0): [0x9dc7e5c5548209ef, 0xe5f1b57e8273db25, 0xcd7472b7376a4446, 0xdf3664221fc3c153],
    (1, 5): [0x5fa4224bda1f4b98, 0x68b4e2aeec08f2a6, 0xc86be87ab6ae5220, 0xa486feb3e452db6f],
    (12345, 77): [0x584c29d43de8a384, 0xa336345dbd7d8deb, 0xc53b719823968166, 0x15f503db068d9a37],
    (2**63 - 1, 2**40): [0xba9a3f65e756295b, 0x68d7b2d9213f90f9, 0x52ca04f86e30fc78, 0x3f503f146b628557],
}
"""The seeded PCG64 state as [state_hi, state_lo, inc_hi, inc_lo]."""


def _port_draws(seed, run_id, n):
    out = np.empty(n)
    fill_random(pcg64_seeded(seed, run_id), out)
    return out


def _numpy_generator(seed, run_id):
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run_id,))))


@pytest.mark.parametrize("key", list(DRAWS))
def test_port_draws_are_the_literal_values(key):
    assert _port_draws(*key, 20).tolist() == DRAWS[key]


@pytest.mark.parametrize("key", list(CHILD_STATE))
def test_port_child_state_and_pcg64_state_are_the_literal_words(key):
    assert [int(v) for v in child_state(*key)] == CHILD_STATE[key]
    assert [int(v) for v in pcg64_seeded(*key)] == PCG64_STATE[key]


@pytest.mark.parametrize("key", list(DRAWS))
def test_numpy_draws_are_the_literal_values(key):
    assert _numpy_generator(*key).random(20).tolist() == DRAWS[key]


@pytest.mark.parametrize("key", list(CHILD_STATE))
def test_numpy_seed_sequence_and_pcg64_state_are_the_literal_words(key):
    seed, run_id = key
    assert [int(v) for v in np.random.SeedSequence(seed, spawn_key=(run_id,)).generate_state(4, np.uint64)] \
        == CHILD_STATE[key]
    st = np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(run_id,))).state["state"]
    hi, lo, inc_hi, inc_lo = PCG64_STATE[key]
    assert (st["state"], st["inc"]) == ((hi << 64) | lo, (inc_hi << 64) | inc_lo)


@pytest.mark.parametrize("seed", [0, 1, 7, 2**32 - 1, 2**32, 2**40 + 3, 2**63 - 1])
def test_port_agrees_with_numpy_spawned_children(seed):
    children = np.random.SeedSequence(seed).spawn(40)
    for run_id in (0, 1, 2, 17, 39):
        want = np.random.Generator(np.random.PCG64(children[run_id])).random(1000)
        assert np.array_equal(_port_draws(seed, run_id, 1000), want), (seed, run_id)


def test_port_agrees_with_numpy_for_large_run_ids():
    for seed, run_id in ((3, 2**32 - 1), (3, 2**32), (2**33 + 1, 2**35 + 7), (0, 2**40)):
        assert np.array_equal(_port_draws(seed, run_id, 64), _numpy_generator(seed, run_id).random(64))


def test_a_stream_continues_across_fills():
    st = pcg64_seeded(5, 3)
    a, b = np.empty(7), np.empty(13)
    fill_random(st, a)
    fill_random(st, b)
    assert np.array_equal(np.concatenate([a, b]), _numpy_generator(5, 3).random(20))


def test_stream_words_are_distinct_and_spell_their_names():
    from gridnav.streams import STREAMS

    assert len(set(STREAMS.values())) == len(STREAMS)
    assert {int.from_bytes(name.encode(), "big"): name for name in STREAMS} == {v: k for k, v in STREAMS.items()}
