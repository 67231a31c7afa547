"""How many processes a stage spawns, by hand."""

import os

from nerfaug.workers import n_workers


def test_n_workers_by_hand(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert [n_workers(0, 10), n_workers(0, 1), n_workers(3, 10), n_workers(3, 2), n_workers(0, 0)] == [2, 1, 3, 2, 1]
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    assert n_workers(0, 100) == 8
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    assert n_workers(0, 5) == 1
