"""The cup model fitted to simulated rig data reproduces the simulator's ground-truth law."""

from __future__ import annotations

import numpy as np
import pytest

from agents.qp.cup_model import LocallyLinearCupModel
from suction_gym.calibration.rig import RigConfig, collect_calibration
from suction_gym.sim.cup_law import CupLaw


@pytest.fixture(scope="module")
def rig_data():
    return collect_calibration(n_samples=800, seed=11, config=RigConfig(), progress=False)


def test_model_reproduces_the_ground_truth_law_on_held_out_samples(rig_data) -> None:
    rng = np.random.default_rng(0)
    order = rng.permutation(len(rig_data.X))
    test, train = order[:160], order[160:]
    model = LocallyLinearCupModel(rig_data.X[train], rig_data.W[train])
    truth = CupLaw.default().contact_wrench(rig_data.X[test])  # noise-free law at the held-out poses
    predicted = model.wrench(rig_data.X[test])
    rmse = np.sqrt(np.mean((predicted - truth) ** 2, axis=0))
    nrmse = rmse / truth.std(axis=0)
    # stated tolerance (docs/cup_model.md), 640 training samples: forces within 0.4 of their
    # spread and 2.5 N, bending torques within 0.5 of their spread (measured: 0.24-0.30, 0.27-0.35)
    assert np.all(nrmse[:3] < 0.4), nrmse
    assert np.all(rmse[:3] < 2.5), rmse
    assert np.all(nrmse[3:5] < 0.5), nrmse
    # and the model beats one global affine stiffness on every force axis
    global_model = LocallyLinearCupModel(rig_data.X[train], rig_data.W[train], method="global")
    global_rmse = np.sqrt(np.mean((global_model.wrench(rig_data.X[test]) - truth) ** 2, axis=0))
    assert np.all(rmse[:3] < 0.7 * global_rmse[:3])


def test_stiffness_is_psd_along_the_rig_data(rig_data) -> None:
    model = LocallyLinearCupModel(rig_data.X, rig_data.W)
    for x in rig_data.X[::20]:
        K = model.stiffness(x)
        assert np.allclose(K, K.T)
        assert np.linalg.eigvalsh(K).min() >= -1e-12
