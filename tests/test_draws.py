"""sensors.Draws: the noise of sample k is np.random.default_rng([seed, stream, k]).standard_normal(size), bitwise,
for every seed, stream and k (words of 32 bits: one, two, three and more; the boundaries between them), in runs of
consecutive samples (the seeding by blocks) and at scattered ones; its PCG64 states are numpy's."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ffdrake.systems.sensors import Draws, _pcg64_states, uint32_words

SETTINGS = settings(derandomize=True, database=None, deadline=None, max_examples=150)
# Integers of 1 to 5 words of 32 bits, with the ends of each word count (0, 2^32 - 1, 2^32, 2^64 - 1, ...).
EDGES = [0, 1] + [(1 << 32 * w) + d for w in (1, 2, 3) for d in (-2, -1, 0, 1)]
integers = st.one_of(st.sampled_from(EDGES), st.integers(0, 2 ** 40), st.integers(0, 2 ** 160))


def reference(seed: int, stream: int, k: int, size: int) -> np.ndarray:
    return np.random.default_rng([seed, stream, k]).standard_normal(size)


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@SETTINGS
@given(seed=integers, stream=st.integers(0, 2 ** 33), k=integers, size=st.integers(0, 40),
       period=st.sampled_from([5e-4, 1e-3, 1.0 / 30.0, 0.1, 1.0]))
def test_a_sample_and_its_neighbours_are_default_rngs_draws(seed, stream, k, size, period):
    draws = Draws(seed, stream, period, size)
    # k = floor(t / period + 1e-9): at t = k period the index is k (the 1e-9 absorbs the product's rounding) for
    # k up to 2^40 or so; beyond, the index of t is whatever the floor gives, which is what is checked.
    for j in (k, k + 1, k + 2, k + 1, k + 40, k):
        t = j * period
        index = int(np.floor(t / period + 1e-9))
        e = draws(t)
        assert same_bits(e, reference(seed, stream, index, size)), (seed, stream, index, size)
        assert not e.flags.writeable


@SETTINGS
@given(seed=integers, stream=st.integers(0, 6), k0=integers, count=st.integers(1, 40))
def test_the_block_states_are_numpys_pcg64_states(seed, stream, k0, count):
    states, incs = _pcg64_states(uint32_words(seed) + uint32_words(stream), k0, count)
    # A block stops where k needs one more 32-bit word.
    assert len(states) == len(incs) == min(count, (1 << 32 * len(uint32_words(k0))) - k0)
    for i, (state, inc) in enumerate(zip(states, incs)):
        pcg = np.random.PCG64(np.random.SeedSequence([seed, stream, k0 + i])).state["state"]
        assert (state, inc) == (pcg["state"], pcg["inc"])


def test_a_long_run_across_the_growing_blocks_and_back():
    """Consecutive samples of a run (blocks of 16 doubling to 4096: every block boundary of 5000 samples), each the
    same as default_rng's, then a jump back to the start (a new block of the fewest)."""
    seed, stream, size, period = 7, 2, 14, 5e-4
    draws = Draws(seed, stream, period, size)
    rng = np.random.default_rng(0)
    checked = {0, 4999, *rng.integers(0, 5000, 200).tolist(),
               *(sum(16 << i for i in range(j)) + d for j in range(1, 10) for d in (-1, 0))}
    for k in range(5000):
        e = draws(k * period)
        if k in checked:
            assert same_bits(e, reference(seed, stream, k, size)), k
    assert same_bits(draws(0.0), reference(seed, stream, 0, size))


def test_one_sample_is_one_draw_held_over_its_period():
    draws = Draws(3, 1, 1e-3, 12)
    first = draws(2e-3)
    assert draws(2.5e-3) is first and draws(2.999e-3) is first
    assert not np.array_equal(draws(3e-3), first)


@pytest.mark.parametrize("seed, stream", [(-1, 2), (0, -3)])
def test_a_negative_seed_or_stream_is_refused(seed, stream):
    with pytest.raises(ValueError, match=">= 0"):
        Draws(seed, stream, 1e-3, 3)


def test_a_time_before_zero_is_refused_as_default_rng_refuses_its_index():
    with pytest.raises(ValueError, match=">= 0"):
        Draws(0, 2, 1e-3, 3)(-1e-3)
