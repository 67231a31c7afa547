import numpy as np
import pytest

from nerfaug.policy.chunking import RecedingHorizon, TemporalEnsembler


def test_temporal_ensembling_hand_values():
    ens = TemporalEnsembler(chunk=3, decay=np.log(2.0))  # weights 1, 1/2, 1/4 from oldest to newest
    ens.push(np.array([[0.0], [10.0], [20.0]]))
    assert ens.pop()[0] == 0.0
    ens.push(np.array([[100.0], [110.0], [120.0]]))
    np.testing.assert_allclose(ens.pop(), [(1 * 10 + 0.5 * 100) / 1.5])
    ens.push(np.array([[200.0], [210.0], [220.0]]))
    np.testing.assert_allclose(ens.pop(), [(1 * 20 + 0.5 * 110 + 0.25 * 200) / 1.75])
    ens.push(np.array([[300.0], [310.0], [320.0]]))  # the first chunk no longer covers this step
    np.testing.assert_allclose(ens.pop(), [(1 * 120 + 0.5 * 210 + 0.25 * 300) / 1.75])
    ens.reset()
    with pytest.raises(RuntimeError):
        ens.pop()


def test_receding_horizon_executes_the_first_actions():
    rh = RecedingHorizon(chunk=4, horizon=2)
    got = []
    for start in (0, 100):
        assert rh.needs_chunk()
        rh.push(np.arange(start, start + 4, dtype=float)[:, None])
        got.append(rh.pop()[0])
        assert not rh.needs_chunk()
        got.append(rh.pop()[0])
    assert got == [0, 1, 100, 101]
    with pytest.raises(ValueError):
        RecedingHorizon(chunk=4, horizon=5)
