"""selgrasp.shapes.padded_size: the buckets that keep eager kernels from compiling once per size."""

import pytest

from selgrasp.shapes import padded_size


@pytest.mark.parametrize("per_octave", [1, 2, 8])
def test_padded_sizes_cover_n_with_bounded_waste_and_few_buckets(per_octave):
    sizes = [padded_size(n, per_octave) for n in range(1, 5000)]
    assert all(m >= n and (m - n) * per_octave <= n for n, m in zip(range(1, 5000), sizes, strict=True)
               if n > per_octave)
    assert len(set(sizes)) <= 14 * per_octave  # 13 octaves (and their top): a few per octave, not one per size


def test_powers_of_two_and_bad_arguments():
    assert [padded_size(n) for n in (0, 1, 2, 3, 5, 1000, 2000)] == [1, 1, 2, 4, 8, 1024, 2048]
    assert padded_size(41_999, per_octave=8) == 45_056
    with pytest.raises(ValueError, match="per_octave"):
        padded_size(10, per_octave=3)
