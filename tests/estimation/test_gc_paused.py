"""``gc_paused``: the collector off inside, its previous state restored after (also on error)."""

from __future__ import annotations

import gc

import pytest

from navsofe.estimation.problem import gc_paused


def test_collector_paused_and_restored():
    was = gc.isenabled()
    try:
        gc.enable()
        with gc_paused():
            assert not gc.isenabled()
            with gc_paused():
                assert not gc.isenabled()
            assert not gc.isenabled()  # the inner one leaves it as it found it
        assert gc.isenabled()
        with pytest.raises(RuntimeError), gc_paused():
            raise RuntimeError("boom")
        assert gc.isenabled()
        gc.disable()
        with gc_paused():
            pass
        assert not gc.isenabled()
    finally:
        (gc.enable if was else gc.disable)()
