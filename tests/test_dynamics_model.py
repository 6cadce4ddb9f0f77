"""Model structure (the contract export/ocp rely on), bad input, predictions, save/load."""

from __future__ import annotations

import json

import numpy as np
import pytest

import moderl_ocp  # noqa: F401  (sets TF_USE_LEGACY_KERAS before TensorFlow loads)
from moderl_ocp.dynamics import MixtureOfSVGPExperts, TrainingSettings, load, save, train
from moderl_ocp.envs import (
    QuadcopterNavigation,
    Transitions,
    collect_initial_dataset,
    paper_scenario,
)

import gpflow  # noqa: E402  isort: skip
from scipy.special import ndtr  # noqa: E402  isort: skip


@pytest.fixture(scope="module")
def data():
    env = QuadcopterNavigation(paper_scenario())
    return collect_initial_dataset(env, num_trajectories=30, seed=5, min_transitions=40)


@pytest.fixture(scope="module")
def model(data):
    return MixtureOfSVGPExperts.from_transitions(
        data, num_inducing_experts=12, num_inducing_gating=15, seed=0
    )


def _perturbed(data, num_experts=2, seed=0):
    """A model whose parameters are not at their initial values."""
    m = MixtureOfSVGPExperts.from_transitions(
        data, num_experts=num_experts, num_inducing_experts=12, num_inducing_gating=15, seed=seed
    )
    rng = np.random.default_rng(seed)
    for module in [*m.experts, m.gating]:
        module.q_mu.assign(0.5 * rng.standard_normal(module.q_mu.shape))
        size = module.q_sqrt.shape[-1]
        module.q_sqrt.assign(
            np.tril(0.1 * rng.standard_normal(module.q_sqrt.shape)) + 0.3 * np.eye(size)
        )
    for e in m.experts:
        e.likelihood.variance.assign(rng.uniform(0.01, 0.1, size=2))
    return m


# ------------------------------------------------------------------------ the contract
def test_structure_matches_the_contract(model, data):
    k, ds, du = 2, data.state_dim, data.action_dim
    assert model.num_experts == k and model.state_dim == ds and model.action_dim == du
    assert isinstance(model, gpflow.Module)
    for expert in model.experts:
        assert isinstance(expert, gpflow.models.SVGP) and expert.whiten
        assert isinstance(expert.kernel, gpflow.kernels.SeparateIndependent)
        assert len(expert.kernel.kernels) == ds
        for kern in expert.kernel.kernels:
            assert isinstance(kern, gpflow.kernels.SquaredExponential)
            assert kern.lengthscales.shape == (ds + du,)
            np.testing.assert_array_equal(kern.lengthscales.numpy(), 1.0)  # Table 1
            assert kern.variance.numpy() == 1.0
        iv = expert.inducing_variable
        assert isinstance(iv, gpflow.inducing_variables.SharedIndependentInducingVariables)
        assert isinstance(iv.inducing_variable, gpflow.inducing_variables.InducingPoints)
        assert iv.inducing_variable.Z.shape == (12, ds + du)
        assert isinstance(expert.mean_function, gpflow.functions.Constant)
        np.testing.assert_array_equal(expert.mean_function.c.numpy(), np.zeros(ds))
        assert isinstance(expert.likelihood, gpflow.likelihoods.Gaussian)
        np.testing.assert_array_equal(expert.likelihood.variance.numpy(), np.ones(ds))
        assert expert.q_mu.shape == (12, ds) and expert.q_sqrt.shape == (ds, 12, 12)
    gating = model.gating
    assert isinstance(gating, gpflow.models.SVGP) and gating.whiten
    assert isinstance(gating.kernel, gpflow.kernels.SquaredExponential)
    np.testing.assert_allclose(gating.kernel.lengthscales.numpy(), np.full(ds, 0.8), rtol=1e-12)
    assert gating.kernel.variance.numpy() == 1.0
    assert isinstance(gating.inducing_variable, gpflow.inducing_variables.InducingPoints)
    assert gating.inducing_variable.Z.shape == (15, ds)
    assert isinstance(gating.mean_function, gpflow.functions.Zero)
    assert isinstance(gating.likelihood, gpflow.likelihoods.Bernoulli)
    assert gating.q_mu.shape == (15, 1)


def test_inducing_inputs_are_subsets_of_the_data(model, data):
    rows = {tuple(r) for r in data.inputs}
    states = {tuple(r) for r in data.states}
    zs = [e.inducing_variable.inducing_variable.Z.numpy() for e in model.experts]
    for z in zs:
        assert all(tuple(r) in rows for r in z) and len({tuple(r) for r in z}) == len(z)
    assert not np.array_equal(zs[0], zs[1])  # separate per expert
    assert all(tuple(r) in states for r in model.gating.inducing_variable.Z.numpy())


def test_fixing_defaults(model):
    """Gating kernel fixed; only the (provisional) desired expert's noise trainable."""
    assert model.desired_mode == 0 and model.desired_mode_source == "pending"
    assert not model.gating.kernel.variance.trainable
    assert not model.gating.kernel.lengthscales.trainable
    assert model.experts[0].likelihood.variance.trainable
    assert not model.experts[1].likelihood.variance.trainable
    assert model.gating.inducing_variable.Z.trainable  # inducing inputs are optimised


def test_user_desired_mode_and_no_fixing(data):
    m = MixtureOfSVGPExperts.from_transitions(
        data, num_inducing_experts=5, num_inducing_gating=5, desired_mode=1, fix_gating_kernel=False
    )
    assert m.desired_mode == 1 and m.desired_mode_source == "user"
    assert m.experts[1].likelihood.variance.trainable
    assert not m.experts[0].likelihood.variance.trainable
    assert m.gating.kernel.lengthscales.trainable
    m2 = MixtureOfSVGPExperts.from_transitions(
        data, num_inducing_experts=5, num_inducing_gating=5, fix_undesired_noise=False
    )
    assert all(e.likelihood.variance.trainable for e in m2.experts)


def test_initial_gating_favours_expert_zero_on_the_data(model, data):
    """u_h = 1 at the gating inducing inputs, so Pr(α = 0) > 0.5 on the data."""
    z = model.gating.inducing_variable.Z.numpy()
    mean, _ = model.predict_gating(z)
    np.testing.assert_allclose(mean[:, 0], 1.0, atol=1e-4)
    assert (model.predict_mode_probability(data.states)[:, 0] > 0.5).all()


def test_softmax_structure(data):
    m = MixtureOfSVGPExperts.from_transitions(
        data, num_experts=3, num_inducing_experts=5, num_inducing_gating=6
    )
    assert m.num_experts == 3 and len(m.experts) == 3
    assert isinstance(m.gating.likelihood, gpflow.likelihoods.Softmax)
    assert isinstance(m.gating.kernel, gpflow.kernels.SeparateIndependent)
    assert len(m.gating.kernel.kernels) == 3
    assert m.gating.q_mu.shape == (6, 3)


# ------------------------------------------------------------------------ bad input
def test_bad_construction_arguments(data):
    with pytest.raises(ValueError, match="num_experts must be an integer >= 2"):
        MixtureOfSVGPExperts.from_transitions(data, num_experts=1)
    with pytest.raises(TypeError, match="num_experts"):
        MixtureOfSVGPExperts.from_transitions(data, num_experts=2.0)
    with pytest.raises(ValueError, match=r"num_inducing_gating=90 is larger than the data set"):
        MixtureOfSVGPExperts.from_transitions(data.subset(np.arange(60)), num_inducing_experts=50)
    with pytest.raises(ValueError, match=r"num_inducing_experts=50 is larger"):
        MixtureOfSVGPExperts.from_transitions(data.subset(np.arange(30)), num_inducing_gating=10)
    with pytest.raises(TypeError, match="transitions must be a moderl_ocp.envs.Transitions"):
        MixtureOfSVGPExperts.from_transitions(data.inputs)
    with pytest.raises(ValueError, match="desired_mode must be in 0..1"):
        MixtureOfSVGPExperts.from_transitions(
            data, num_inducing_experts=5, num_inducing_gating=5, desired_mode=2
        )
    with pytest.raises(ValueError, match="noise_variance must be a finite number > 0"):
        MixtureOfSVGPExperts.from_transitions(
            data, num_inducing_experts=5, num_inducing_gating=5, noise_variance=-1.0
        )


def _with_nan(data, where):
    arrays = {
        "states": data.states.copy(),
        "actions": data.actions.copy(),
        "next": data.next_states.copy(),
    }
    arrays[where][3, 1] = np.nan if where != "next" else np.inf
    return Transitions(arrays["states"], arrays["actions"], arrays["next"])


@pytest.mark.parametrize("where", ["states", "actions", "next"])
def test_non_finite_data_is_rejected_before_training(model, data, where):
    bad = _with_nan(data, where)
    with pytest.raises(ValueError, match="must be finite"):
        MixtureOfSVGPExperts.from_transitions(bad, num_inducing_experts=5, num_inducing_gating=5)
    before = [v.numpy().copy() for v in model.trainable_variables]
    with pytest.raises(ValueError, match="must be finite"):
        train(model, bad, TrainingSettings(progress_bar=False))
    for a, v in zip(before, model.trainable_variables, strict=True):
        np.testing.assert_array_equal(a, v.numpy())  # nothing was trained


def test_wrong_dimensions_are_rejected(model):
    rng = np.random.default_rng(0)
    other = Transitions(
        rng.normal(size=(20, 3)), rng.normal(size=(20, 2)), rng.normal(size=(20, 3))
    )
    with pytest.raises(ValueError, match=r"transitions have \(Ds=3, Du=2\) but the model expects"):
        train(model, other, TrainingSettings(progress_bar=False))
    with pytest.raises(TypeError, match="transitions must be"):
        train(model, (1, 2), TrainingSettings(progress_bar=False))
    with pytest.raises(ValueError, match="transitions is empty"):
        train(model, Transitions.empty(2, 2), TrainingSettings(progress_bar=False))
    with pytest.raises(ValueError, match=r"states must have shape \(N, 2\); got shape \(4, 3\)"):
        model.predict_mode_probability(np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"must be a 2-D array"):
        model.predict_mode_probability(np.zeros(2))
    with pytest.raises(ValueError, match=r"inputs must have shape \(N, 4\)"):
        model.predict_experts_f(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="same number of rows"):
        model.predict_next_state(np.zeros((4, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="must be finite"):
        model.predict_gating(np.full((1, 2), np.nan))


@pytest.mark.parametrize(
    ("field", "value"),
    [("learning_rate", 0.0), ("batch_size", 0), ("patience", 1.5), ("min_delta", -1.0),
     ("estimator", "laplace"), ("num_expert_samples", 0), ("max_epochs", True)],
)  # fmt: skip
def test_bad_training_settings(field, value):
    with pytest.raises(ValueError, match=f"TrainingSettings.{field}"):
        TrainingSettings(**{field: value})


def test_settings_are_frozen_and_documented():
    settings = TrainingSettings()
    with pytest.raises(AttributeError):
        settings.learning_rate = 1.0  # type: ignore[misc]
    assert (settings.learning_rate, settings.batch_size, settings.max_epochs) == (0.01, 64, 20_000)
    assert (settings.patience, settings.min_delta) == (50, 0.0)
    assert (settings.num_gating_samples, settings.num_expert_samples) == (1, 1)


# ------------------------------------------------------------------------ predictions
def test_mode_probability_closed_form(data):
    m = _perturbed(data)
    mean, var = (a.numpy() for a in m.gating.predict_f(data.states))
    probs = m.predict_mode_probability(data.states)
    np.testing.assert_allclose(probs[:, 0], ndtr(mean[:, 0] / np.sqrt(1 + var[:, 0])), atol=1e-14)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-14)
    # Monte Carlo over h of Φ(h) agrees (the probit integral identity)
    rng = np.random.default_rng(0)
    h = mean[:, 0] + np.sqrt(var[:, 0]) * rng.standard_normal((20_000, len(data)))
    np.testing.assert_allclose(ndtr(h).mean(axis=0), probs[:, 0], atol=0.02)


def test_softmax_mode_probability_against_monte_carlo(data):
    m = _perturbed(data, num_experts=3)
    mean, var = m.predict_gating(data.states)
    rng = np.random.default_rng(7)
    h = mean + np.sqrt(var) * rng.standard_normal((20_000, *mean.shape))
    ref = np.exp(h) / np.exp(h).sum(axis=-1, keepdims=True)
    probs = m.predict_mode_probability(data.states, num_samples=5000)
    np.testing.assert_allclose(probs, ref.mean(axis=0), atol=0.02)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(probs, m.predict_mode_probability(data.states, num_samples=5000))


def test_expert_predictions_split_epistemic_and_aleatoric(data):
    m = _perturbed(data)
    f_mean, f_var = m.predict_experts_f(data.inputs)
    y_mean, y_var = m.predict_experts_delta(data.inputs)
    assert f_mean.shape == f_var.shape == (2, len(data), 2)
    np.testing.assert_array_equal(f_mean, y_mean)
    np.testing.assert_allclose(
        y_var - f_var, np.broadcast_to(m.noise_variances[:, None], f_var.shape)
    )
    for k, expert in enumerate(m.experts):
        ref_mean, ref_var = expert.predict_y(data.inputs)
        np.testing.assert_allclose(y_mean[k], ref_mean, atol=1e-10)
        np.testing.assert_allclose(y_var[k], ref_var, atol=1e-10)


def test_mode_entropy(data):
    m = _perturbed(data)
    p = m.predict_mode_probability(data.states)
    np.testing.assert_allclose(m.predict_mode_entropy(data.states), -(p * np.log(p)).sum(axis=1))
    assert (m.predict_mode_entropy(data.states) <= np.log(2) + 1e-12).all()


def test_next_state_moments_match_samples(data):
    m = _perturbed(data)
    s, a = data.states[:5], data.actions[:5]
    mean, var = m.predict_next_state(s, a)
    reps = 4000  # rows are sampled independently, so one call on tiled rows suffices
    draws = m.sample_next_state(np.tile(s, (reps, 1)), np.tile(a, (reps, 1)), rng=0)
    draws = draws.reshape(reps, 5, 2)
    np.testing.assert_allclose(draws.mean(axis=0), mean, atol=4 * np.sqrt(var.max() / 4000))
    np.testing.assert_allclose(draws.var(axis=0), var, rtol=0.15)
    probs = m.predict_mode_probability(s).T[:, :, None]
    mu, _ = m.predict_experts_delta(np.concatenate([s, a], axis=1))
    np.testing.assert_allclose(mean, s + (probs * mu).sum(axis=0), atol=1e-14)
    np.testing.assert_array_equal(m.sample_next_state(s, a, 3), m.sample_next_state(s, a, 3))


# ------------------------------------------------------------------------ save / load
@pytest.mark.parametrize("num_experts", [2, 3])
def test_save_load_round_trip(data, tmp_path, num_experts):
    m = _perturbed(data, num_experts=num_experts)
    m.set_desired_mode(1)
    path = save(m, tmp_path / "model")
    assert sorted(p.name for p in path.iterdir()) == ["config.json", "params.npz"]
    loaded = load(path)
    assert loaded.config() == m.config()
    for a, b in zip(gpflow.utilities.parameter_dict(loaded).values(),
                    gpflow.utilities.parameter_dict(m).values(), strict=True):  # fmt: skip
        np.testing.assert_array_equal(a.numpy(), b.numpy())
        assert a.trainable == b.trainable
    np.testing.assert_allclose(
        loaded.predict_mode_probability(data.states), m.predict_mode_probability(data.states),
        atol=1e-12, rtol=0,
    )  # fmt: skip
    for x, y in zip(
        loaded.predict_experts_delta(data.inputs), m.predict_experts_delta(data.inputs), strict=True
    ):
        np.testing.assert_allclose(x, y, atol=1e-12, rtol=0)


def test_load_rejects_mismatched_files(data, tmp_path):
    m = _perturbed(data)
    save(m, tmp_path / "a")
    save(_perturbed(data, seed=1), tmp_path / "b")
    (tmp_path / "a" / "params.npz").write_bytes((tmp_path / "b" / "params.npz").read_bytes())
    with pytest.raises(ValueError, match="checksum differs"):
        load(tmp_path / "a")
    with pytest.raises(FileNotFoundError, match="config.json is missing"):
        load(tmp_path / "nowhere")
    config = json.loads((tmp_path / "b" / "config.json").read_text())
    config["format"] = "something-else"
    (tmp_path / "b" / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="format"):
        load(tmp_path / "b")


def test_trainer_is_reused_and_does_not_keep_the_model_alive(data):
    import gc
    import weakref

    from moderl_ocp.dynamics import training as training_lib

    m = MixtureOfSVGPExperts.from_transitions(data, num_inducing_experts=5, num_inducing_gating=5)
    train(m, data, TrainingSettings(max_epochs=2, progress_bar=False))
    trainer = m.trainer
    # epochs, patience, seed and the progress bar need no new graph or optimiser
    settings = TrainingSettings(max_epochs=3, patience=2, progress_bar=True, seed=7)
    history = train(m, data, settings)
    assert m.trainer is trainer and len(history) <= 3
    assert trainer.run_epoch.experimental_get_tracing_count() == 1
    new = training_lib._trainer_for(m, TrainingSettings(learning_rate=0.001))
    assert new is not trainer and m.trainer is new  # new step size: new Adam
    del new
    ref = weakref.ref(m)
    del m, trainer
    gc.collect()
    assert ref() is None
