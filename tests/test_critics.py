"""The stacked critics: the Q values, gradients and initial weights of SB3's separate networks, in one pass."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import FlattenExtractor

from sb3_difffp.diffusion.critics import StackedCritic

OBS = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
ACTIONS = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def make(cls, n_critics=2, net_arch=(32, 16), seed=0):
    th.manual_seed(seed)
    return cls(OBS, ACTIONS, list(net_arch), FlattenExtractor(OBS), 3, n_critics=n_critics, share_features_extractor=False)


@pytest.mark.parametrize("n_critics", [1, 2, 3])
@pytest.mark.parametrize("net_arch", [(), (32,), (32, 16)])
def test_stacked_critic_is_sb3s_critic_in_one_pass(n_critics, net_arch):
    separate, stacked = make(ContinuousCritic, n_critics, net_arch), make(StackedCritic, n_critics, net_arch)
    obs, actions = th.randn(7, 3), th.randn(7, 2, requires_grad=True)
    expected, found = separate(obs, actions), stacked(obs, actions)
    assert len(found) == n_critics
    for q_separate, q_stacked in zip(expected, found):
        th.testing.assert_close(q_stacked, q_separate)  # the same seed draws the same weights
    th.testing.assert_close(stacked.q1_forward(obs, actions), expected[0])
    th.testing.assert_close(stacked.min_forward(obs, actions), th.min(th.cat(expected, dim=1), dim=1, keepdim=True).values)
    (grad_separate,) = th.autograd.grad(sum(q.sum() for q in expected), actions)
    (grad_stacked,) = th.autograd.grad(stacked.stacked_forward(obs, actions).sum(), actions)
    th.testing.assert_close(grad_stacked, grad_separate)


def test_stacked_critic_trains_each_network_on_its_own_loss():
    stacked = make(StackedCritic)
    obs, actions = th.randn(7, 3), th.randn(7, 2)
    q_first, _ = stacked(obs, actions)
    q_first.sum().backward()
    last = stacked.q_net[-1]
    assert last.weight.grad[0].abs().sum() > 0 and last.weight.grad[1].abs().sum() == 0


@pytest.mark.parametrize("net_arch", [(), (32, 16)])
def test_stacked_critic_computes_what_its_modules_compute_to_the_bit(net_arch):
    # Its layers run as functions (no module call per layer): the numbers and gradients of calling q_net.
    stacked = make(StackedCritic, 2, net_arch)
    obs, actions = th.randn(7, 3), th.randn(7, 2, requires_grad=True)
    found = stacked.stacked_forward(obs, actions)
    expected = stacked.q_net(th.cat([stacked.extract_features(obs, stacked.features_extractor), actions], dim=1))
    assert th.equal(found, expected)
    inputs = [actions, *stacked.parameters()]
    grads = th.autograd.grad(found.square().sum(), inputs, retain_graph=True)
    for grad, expected_grad in zip(grads, th.autograd.grad(expected.square().sum(), inputs), strict=True):
        assert th.equal(grad, expected_grad)
