"""Moving the gating's inducing inputs onto visited states (posterior carried over), and the
responsibilities with which the agent infers, from data alone, which mode governed a step."""

from __future__ import annotations

import numpy as np
import pytest

import moderl_ocp  # noqa: F401  (sets TF_USE_LEGACY_KERAS before TensorFlow loads)
from moderl_ocp.dynamics import (
    MixtureOfSVGPExperts,
    TrainingSettings,
    refresh_gating_inducing,
    train,
)
from moderl_ocp.dynamics.inducing import farthest_point_subset, move_inducing_inputs
from moderl_ocp.testing.data import synthetic_two_mode


@pytest.fixture(scope="module")
def trained():
    data = synthetic_two_mode(300, seed=0)
    model = MixtureOfSVGPExperts.from_transitions(
        data, num_inducing_experts=20, num_inducing_gating=20, seed=0, fix_undesired_noise=False
    )
    train(model, data, TrainingSettings(batch_size=300, learning_rate=0.02, progress_bar=False))
    return model, data


def test_moving_inducing_inputs_keeps_the_posterior_at_the_new_inputs(trained):
    """q(u') is the old posterior at Z': GPflow's predict_f before and after agree there."""
    model, _ = trained
    gating = model.gating
    old_z = gating.inducing_variable.Z.numpy().copy()
    old = (gating.q_mu.numpy().copy(), gating.q_sqrt.numpy().copy())
    new_z = np.linspace(-2.9, 2.9, len(old_z))[:, None]
    before_mean, before_cov = (v.numpy() for v in gating.predict_f(new_z, full_cov=True))
    try:
        move_inducing_inputs(gating, new_z)
        after_mean, after_cov = (v.numpy() for v in gating.predict_f(new_z, full_cov=True))
        np.testing.assert_allclose(after_mean, before_mean, atol=1e-5)
        np.testing.assert_allclose(after_cov, before_cov, atol=1e-5)
        assert np.allclose(gating.inducing_variable.Z.numpy(), new_z)
    finally:
        gating.inducing_variable.Z.assign(old_z)
        gating.q_mu.assign(old[0])
        gating.q_sqrt.assign(old[1])


def test_refresh_spreads_the_gating_inputs_over_the_visited_states(trained):
    model, data = trained
    state = [v.numpy().copy() for v in (model.gating.inducing_variable.Z, model.gating.q_mu,
                                         model.gating.q_sqrt)]  # fmt: skip
    probs_before = model.predict_mode_probability(data.states)
    try:
        z = refresh_gating_inducing(model, data.states, seed=0)
        assert z.shape == (model.num_inducing_gating, 1)
        assert all(np.any(np.all(data.states == row, axis=1)) for row in z)  # data points
        gaps = np.diff(np.sort(z[:, 0]))
        assert gaps.max() < 3 * 6.0 / len(z)  # covers [−3, 3] without large holes
        probs_after = model.predict_mode_probability(data.states)
        # 25 space-filling points represent the same boundary: few predictions move
        assert np.mean(np.abs(probs_after - probs_before) < 0.1) > 0.9
    finally:
        for var, value in zip((model.gating.inducing_variable.Z, model.gating.q_mu,
                               model.gating.q_sqrt), state, strict=True):  # fmt: skip
            var.assign(value)


def test_farthest_point_subset():
    pts = np.array([[0.0], [0.1], [1.0], [2.0], [2.05]])
    idx = farthest_point_subset(pts, 3, seed=0)
    assert len(set(idx.tolist())) == 3
    chosen = np.sort(pts[idx, 0])
    assert chosen[0] <= 0.1 and chosen[-1] >= 2.0 and 0.9 <= chosen[1] <= 1.1
    with pytest.raises(ValueError, match="size"):
        farthest_point_subset(pts, 6)


def test_responsibilities_recover_the_hidden_mode_of_held_out_transitions(trained):
    model, _ = trained
    held = synthetic_two_mode(300, seed=11)
    post = model.predict_responsibilities(held.states, held.actions, held.next_states)
    assert post.shape == (300, 2) and np.allclose(post.sum(axis=1), 1.0)
    # the expert of each true mode (label switching allowed), read off the gating alone
    gate = model.predict_mode_probability(held.states).argmax(axis=1)
    expert_of = {m: int(np.bincount(gate[held.modes == m], minlength=2).argmax()) for m in (0, 1)}
    assert sorted(expert_of.values()) == [0, 1]
    truth = np.array([expert_of[m] for m in held.modes])
    assert np.mean(post.argmax(axis=1) == truth) >= 0.95
    # the transitions add evidence beyond the gating: near the boundary they decide better
    near = np.abs(held.states[:, 0] - 0.5) < 0.3
    assert np.mean(post.argmax(axis=1)[near] == truth[near]) >= np.mean(gate[near] == truth[near])
    with pytest.raises(ValueError, match="next_states"):
        model.predict_responsibilities(held.states, held.actions, held.next_states[:5])


@pytest.mark.parametrize("prior_mean", [0.0, 1.0])
def test_gating_prior_mean_sets_the_belief_far_from_data(prior_mean, tmp_path):
    """Far from all data Pr(α = 0) = Φ(c / √(1 + σ²_h)) with σ²_h → the kernel variance 1;
    the fixed mean survives save/load and the snapshot (the export's numbers)."""
    from scipy.special import ndtr

    from moderl_ocp.dynamics import load, save
    from moderl_ocp.export import snapshot
    from moderl_ocp.ocp import ModelFunctions

    data = synthetic_two_mode(120, seed=4)
    model = MixtureOfSVGPExperts.from_transitions(
        data, num_inducing_experts=10, num_inducing_gating=10, seed=0, desired_mode=0,
        gating_prior_mean=prior_mean,
    )  # fmt: skip
    assert model.gating_prior_mean == prior_mean
    far = np.array([[40.0]])
    expected = ndtr(prior_mean / np.sqrt(2.0))
    assert model.predict_mode_probability(far)[0, 0] == pytest.approx(expected, abs=1e-6)
    mean, _ = model.predict_gating(data.states[:5])
    np.testing.assert_allclose(mean[:, 0], 1.0, atol=0.05)  # h ≈ 1 on the data, with or without c
    save(model, tmp_path / "m")
    again = load(tmp_path / "m")
    assert again.gating_prior_mean == prior_mean
    fns = ModelFunctions.from_snapshot(snapshot(again))
    assert float(fns.mode_probability(far.T, np.zeros((1, 1)))) == pytest.approx(expected, abs=1e-6)
    assert len(model.trainable_variables) == len(
        MixtureOfSVGPExperts.from_transitions(
            data, num_inducing_experts=10, num_inducing_gating=10, seed=0, desired_mode=0
        ).trainable_variables
    )  # the prior mean is fixed, not learned
