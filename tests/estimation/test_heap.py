"""The collector's scans during a run leave out the caller's objects, and only during it."""

import gc

from navsofe.estimation.heap import long_lived_frozen


def test_frozen_within_the_block_and_given_back_by_the_outermost():
    assert gc.get_freeze_count() == 0
    kept = [[i] for i in range(100)]
    with long_lived_frozen():
        n = gc.get_freeze_count()
        assert n >= len(kept)
        with long_lived_frozen():
            assert gc.get_freeze_count() == n  # an inner block freezes nothing more
        assert gc.get_freeze_count() == n
        a = []
        a.append(a)  # the run's own cycles are still collected
        del a
        assert gc.collect() >= 1
    assert gc.get_freeze_count() == 0


def test_a_covariance_run_leaves_nothing_frozen():
    import navsofe

    navsofe.run("demo", mode="covariance", progress=False)
    assert gc.get_freeze_count() == 0
