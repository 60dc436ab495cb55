"""The counter hash's vectorised forms are the scalar one, element by element, to the bit."""

import numpy as np

from world.streams import counter_uniform, counter_uniform_array, counter_uniform_pair, counter_uniform_words, pack


def test_words_equal_the_scalar_hash():
    rng = np.random.default_rng(1)
    for key in (0, 5, (1 << 64) - 1):
        words = [pack(int(a), int(b), int(c), int(d)) for a, b, c, d in
                 zip(rng.integers(0, 1 << 8, 300), rng.integers(0, 1 << 12, 300), rng.integers(0, 1 << 20, 300),
                     rng.integers(0, 1 << 24, 300))]
        assert counter_uniform_words(key, np.array(words, dtype=np.uint64)).tolist() == [counter_uniform(key, w) for w in words]


def test_arrays_equal_the_pairwise_hash():
    rng = np.random.default_rng(2)
    a, b = rng.integers(0, 1 << 20, (17, 1)), rng.integers(0, 1 << 24, (1, 23))
    for key in (0, 0x5EED_0F_71E5, (1 << 64) - 1):
        grid = counter_uniform_array(key, a, b)
        assert grid.shape == (17, 23)
        assert all(grid[i, j] == counter_uniform_pair(key, int(a[i, 0]), int(b[0, j])) for i in range(17) for j in range(23))
        assert float(counter_uniform_array(key, 3, 4)) == counter_uniform_pair(key, 3, 4)


def test_the_vectorised_hashes_wrap_around_without_a_floating_point_error():
    """They wrap around in uint64 (every multiplication overflows) with no errstate of their own: under
    numpy's strictest error handling, 0-d and n-d arrays alike, the same bits as the scalar hash."""
    words = [pack(1, 1, 7, 3), pack(255, 4095, (1 << 20) - 1, (1 << 24) - 1)]
    with np.errstate(all="raise"):
        for key in (0, (1 << 64) - 1):
            vectorised = counter_uniform_words(key, np.array(words, dtype=np.uint64)).tolist()
            assert vectorised == [counter_uniform(key, w) for w in words]
            assert float(counter_uniform_words(key, np.uint64(words[1]))) == counter_uniform(key, words[1])
            assert float(counter_uniform_array(key, 3, 4)) == counter_uniform_pair(key, 3, 4)
            assert counter_uniform_array(key, np.arange(3)[:, None], np.arange(2)[None, :]).shape == (3, 2)
