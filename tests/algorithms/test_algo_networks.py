"""Networks: output ranges and shapes, soft target updates, the running observation normalizer."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from algorithms.networks import DeterministicActor, GaussianActorCritic, ObsNormalizer, QCritic, soft_update

pytestmark = pytest.mark.fast


def test_shapes_and_action_range() -> None:
    torch.manual_seed(0)
    actor = DeterministicActor(5, 3, (16, 16, 16))
    critic = QCritic(5, 3, (16, 16, 16))
    obs = 100.0 * torch.randn(7, 5)  # huge inputs still give actions in [-1, 1]
    a = actor(obs)
    assert a.shape == (7, 3) and torch.all(a.abs() <= 1.0)
    assert critic(obs, a).shape == (7,)
    assert len([m for m in actor.net if isinstance(m, torch.nn.Linear)]) == 4  # 3 hidden + output


def test_gaussian_policy_sampling_uses_its_generator() -> None:
    torch.manual_seed(0)
    model = GaussianActorCritic(4, 2, (8,))
    obs = torch.randn(3, 4)
    a1 = model.sample(obs, torch.Generator().manual_seed(1))
    torch.manual_seed(123)  # the global RNG does not matter
    a2 = model.sample(obs, torch.Generator().manual_seed(1))
    assert torch.equal(a1, a2) and a1.shape == (3, 2)
    assert model.v(obs).shape == (3,)
    assert model.dist(obs).log_prob(a1).shape == (3, 2)


def test_soft_update_is_polyak_averaging() -> None:
    src, dst = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    with torch.no_grad():
        for p in src.parameters():
            p.fill_(1.0)
        for p in dst.parameters():
            p.fill_(0.0)
    soft_update(dst, src, 0.01)
    assert all(torch.allclose(p, torch.full_like(p, 0.01)) for p in dst.parameters())


def test_obs_normalizer_matches_numpy_over_batches() -> None:
    rng = np.random.default_rng(0)
    data = rng.normal([1.0, -50.0, 1e3], [0.1, 5.0, 200.0], (300, 3))
    norm = ObsNormalizer(3)
    assert np.array_equal(norm.normalize(data[:2]), data[:2].astype(np.float32))  # no stats yet
    for chunk in np.array_split(data, 7):
        norm.update(chunk)
    np.testing.assert_allclose(norm.mean, data.mean(axis=0), rtol=1e-10)
    np.testing.assert_allclose(norm.var, data.var(axis=0), rtol=1e-8)
    z = norm.normalize(data)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-5)
    np.testing.assert_allclose(z.std(axis=0), 1.0, atol=1e-4)
    assert np.abs(norm.normalize(np.array([0.0, 0.0, 1e9]))).max() == norm.clip
    other = ObsNormalizer(3)
    other.load_state_dict(norm.state_dict())
    np.testing.assert_array_equal(other.normalize(data), z)


def test_disabled_normalizer_passes_through() -> None:
    norm = ObsNormalizer(2, enabled=False)
    norm.update(np.ones((5, 2)) * 9.0)
    x = np.array([[3.0, 4.0]])
    np.testing.assert_array_equal(norm.normalize(x), x)
