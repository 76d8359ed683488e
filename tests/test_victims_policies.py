"""The PyTorch zoo networks equal an independent NumPy transcription of gym_compete's TF graphs
(BasicLSTMCell, LSTMPolicy, MlpPolicyValue), step by step, on random and on the published weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_ere.victims.policies import ZooLSTMPolicy, ZooMLPPolicy, build_zoo_policy, tf_lstm_to_torch
from torchrl_ere.victims.zoo import Architecture, load_zoo_params

@pytest.fixture(autouse=True)
def _no_grad():
    with torch.no_grad():
        yield


# -- NumPy reference: read straight off the TF code, from the flat vector, in float64 -----------------


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def tf_basic_lstm_cell(x, c, h, kernel, bias, forget_bias=1.0):
    """tf.contrib.rnn.BasicLSTMCell: [x, h] @ kernel + bias -> i, j, f, o."""
    i, j, f, o = np.split(np.concatenate([x, h], -1) @ kernel + bias, 4, axis=-1)
    c = c * _sigmoid(f + forget_bias) + _sigmoid(i) * np.tanh(j)
    return c, np.tanh(c) * _sigmoid(o)


class _Reader:
    """Takes consecutive variables off the flat vector, as setFromFlat assigns them."""

    def __init__(self, flat):
        self.flat, self.pos = np.asarray(flat, np.float64), 0

    def take(self, *shape):
        n = int(np.prod(shape))
        out = self.flat[self.pos:self.pos + n].reshape(shape)
        self.pos += n
        return out

    def filter(self, dim):
        s, ss, n = self.take(*dim), self.take(*dim), self.take()
        mean = s / n
        return mean, np.sqrt(np.maximum(ss / n - mean**2, 1e-2))


class NumpyLSTMPolicy:
    def __init__(self, flat, o, a, h=128):
        r = _Reader(flat)
        self.ret = r.filter(())
        self.ob = r.filter((o,))
        self.towers = []
        for out in (1, a):
            self.towers.append(dict(w=r.take(o, h), b=r.take(h), k=r.take(2 * h, 4 * h), kb=r.take(4 * h),
                                    ow=r.take(h, out), ob=r.take(out)))
        self.logstd = r.take(1, a)
        assert r.pos == len(flat)
        self.h = h

    def run(self, observations, noise=None):
        """Actions, values, policy-LSTM states for one episode (state zero at its start)."""
        state = [(np.zeros(self.h), np.zeros(self.h)) for _ in self.towers]
        acts, values, cs = [], [], []
        for t, obs in enumerate(observations):
            obz = np.clip((obs - self.ob[0]) / self.ob[1], -5.0, 5.0)
            outs = []
            for k, tw in enumerate(self.towers):
                x = np.maximum(obz @ tw["w"] + tw["b"], 0.0)
                c, h = tf_basic_lstm_cell(x, *state[k], tw["k"], tw["kb"])
                state[k] = (c, h)
                outs.append(h @ tw["ow"] + tw["ob"])
            mean = outs[1]
            acts.append(mean if noise is None else mean + np.exp(self.logstd[0]) * noise[t])
            values.append(outs[0][0] * self.ret[1] + self.ret[0])
            cs.append(state[1][0])
        return np.array(acts), np.array(values), np.array(cs)


class NumpyMLPPolicy:
    def __init__(self, flat, o, a, h=64):
        r = _Reader(flat)
        self.ret = r.filter(())
        self.ob = r.filter((o,))
        self.value = [(r.take(o, h), r.take(h)), (r.take(h, h), r.take(h)), (r.take(h, 1), r.take(1))]
        self.policy = [(r.take(o, h), r.take(h)), (r.take(h, h), r.take(h)), (r.take(h, a), r.take(a))]
        self.logstd = r.take(1, a)
        assert r.pos == len(flat)

    def run(self, observations):
        obz = np.clip((observations - self.ob[0]) / self.ob[1], -5.0, 5.0)

        def tower(layers, x):
            for w, b in layers[:-1]:
                x = np.tanh(x @ w + b)
            return x @ layers[-1][0] + layers[-1][1]

        return tower(self.policy, obz), tower(self.value, obz)[:, 0] * self.ret[1] + self.ret[0]


# -- helpers ------------------------------------------------------------------------------------------

def _random_flat(arch: Architecture, rng) -> np.ndarray:
    """Random weights with a plausible observation filter (count > 0, sumsq >= sum^2 / count)."""
    flat = rng.normal(0.0, 0.15, arch.n_params).astype(np.float32)
    o = arch.obs_dim
    count = 50.0
    mean, std = rng.normal(0, 1, o), rng.uniform(0.05, 2.0, o)
    flat[0:3] = [3.0, 20.0, 10.0]
    flat[3:3 + o] = mean * count
    flat[3 + o:3 + 2 * o] = (std**2 + mean**2) * count
    flat[3 + 2 * o] = count
    return flat


def _rollout(policy, observations, is_init):
    """Runs the torch policy over [T, B, obs] carrying its tensordict, as the env does."""
    td = TensorDict(batch_size=observations.shape[1:2])
    acts, values, cs = [], [], []
    for t in range(len(observations)):
        td.set("observation", torch.as_tensor(observations[t], dtype=torch.float32))
        td.set("is_init", torch.as_tensor(is_init[t]).reshape(-1, 1))
        td = policy(td)
        acts.append(td["action"].numpy().copy())
        values.append(td["state_value"][..., 0].numpy().copy())
        cs.append(td["zoo_policy_c"].numpy().copy() if "zoo_policy_c" in td.keys() else None)
    return np.array(acts), np.array(values), cs


# -- the cell on its own -----------------------------------------------------------------------------

@pytest.mark.parametrize("in_dim, hidden", [(5, 3), (128, 128)])
def test_torch_lstm_cell_equals_tf_basic_lstm_cell(in_dim, hidden):
    rng = np.random.default_rng(in_dim)
    kernel = rng.normal(0, 0.3, (in_dim + hidden, 4 * hidden)).astype(np.float32)
    bias = rng.normal(0, 0.3, 4 * hidden).astype(np.float32)
    cell = torch.nn.LSTMCell(in_dim, hidden)
    cell.load_state_dict(tf_lstm_to_torch(kernel, bias, in_dim))
    c = h = np.zeros((2, hidden))
    tc, th = torch.zeros(2, hidden), torch.zeros(2, hidden)
    for _ in range(12):
        x = rng.normal(0, 1, (2, in_dim))
        c, h = tf_basic_lstm_cell(x, c, h, kernel.astype(np.float64), bias.astype(np.float64))
        with torch.no_grad():
            th, tc = cell(torch.as_tensor(x, dtype=torch.float32), (th, tc))
        np.testing.assert_allclose(tc.numpy(), c, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(th.numpy(), h, rtol=1e-4, atol=1e-5)


def test_lstm_conversion_swaps_gates_and_shifts_forget_bias():
    hidden, in_dim = 2, 1
    bias = np.arange(8, dtype=np.float32)  # i=[0,1] j=[2,3] f=[4,5] o=[6,7]
    kernel = np.tile(np.arange(8, dtype=np.float32), (3, 1))
    sd = tf_lstm_to_torch(kernel, bias, in_dim)
    assert sd["bias_ih"].tolist() == [0, 1, 5, 6, 2, 3, 6, 7]  # i, f+1, g(=j), o
    assert sd["bias_hh"].tolist() == [0.0] * 8
    assert sd["weight_ih"][:, 0].tolist() == [0, 1, 4, 5, 2, 3, 6, 7]
    assert sd["weight_hh"].shape == (8, hidden)
    with pytest.raises(ValueError, match="do not fit input"):
        tf_lstm_to_torch(kernel, bias, 2)


# -- whole policies, random weights ------------------------------------------------------------------

def _episodes(rng, T, B, o, scale=2.0):
    obs = rng.normal(0, scale, (T, B, o))
    is_init = np.zeros((T, B), bool)
    is_init[0] = True
    is_init[5, 1] = True  # env 1 starts a new episode at t=5
    return obs, is_init


def test_lstm_policy_equals_numpy_step_by_step_random_weights():
    arch = Architecture("lstm", 11, 3)
    rng = np.random.default_rng(0)
    flat = _random_flat(arch, rng)
    policy = ZooLSTMPolicy(flat, arch, compute_value=True)
    ref = NumpyLSTMPolicy(flat, 11, 3)
    obs, is_init = _episodes(rng, 9, 2, 11)
    acts, values, cs = _rollout(policy, obs, is_init)
    for b, starts in ((0, [0]), (1, [0, 5])):
        for s, e in zip(starts, starts[1:] + [9]):
            a, v, c = ref.run(obs[s:e, b])
            np.testing.assert_allclose(acts[s:e, b], a, rtol=1e-4, atol=1e-5)
            np.testing.assert_allclose(values[s:e, b], v, rtol=1e-4, atol=1e-4)
            np.testing.assert_allclose(np.array([x[b] for x in cs[s:e]]), c, rtol=1e-4, atol=1e-5)


def test_mlp_policy_equals_numpy_random_weights():
    arch = Architecture("mlp", 7, 4)
    rng = np.random.default_rng(1)
    flat = _random_flat(arch, rng)
    policy = ZooMLPPolicy(flat, arch, compute_value=True)
    obs = rng.normal(0, 2, (6, 7))
    td = policy(TensorDict(observation=torch.as_tensor(obs, dtype=torch.float32),
                           is_init=torch.zeros(6, 1, dtype=torch.bool), batch_size=[6]))
    a, v = NumpyMLPPolicy(flat, 7, 4).run(obs)
    np.testing.assert_allclose(td["action"].numpy(), a, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(td["state_value"][:, 0].numpy(), v, rtol=1e-4, atol=1e-4)


def test_batch_dims_and_reset():
    arch = Architecture("lstm", 6, 2)
    policy = ZooLSTMPolicy(_random_flat(arch, np.random.default_rng(2)), arch)
    obs = torch.randn(4, 6)
    single = TensorDict(observation=obs[0], is_init=torch.tensor([True]))
    single = policy(single)
    assert single["action"].shape == (2,) and single["zoo_policy_h"].shape == (128,)
    batched = policy(TensorDict(observation=obs, is_init=torch.ones(4, 1, dtype=torch.bool), batch_size=[4]))
    assert batched["action"].shape == (4, 2)
    torch.testing.assert_close(batched["action"][0], single["action"])
    # Second step: the state matters, and is_init=True discards it.
    second = policy(single.clone().set("observation", obs[1]).set("is_init", torch.tensor([False])))
    fresh = policy(TensorDict(observation=obs[1], is_init=torch.tensor([True])))
    assert not torch.allclose(second["action"], fresh["action"])
    restarted = policy(second.clone().set("observation", obs[1]).set("is_init", torch.tensor([True])))
    torch.testing.assert_close(restarted["action"], fresh["action"])
    with pytest.raises(ValueError, match="observation has 5 entries, the zoo network expects 6"):
        policy(TensorDict(observation=torch.zeros(5), is_init=torch.tensor([True])))
    with pytest.raises(KeyError, match="is_init"):
        policy(TensorDict(observation=torch.zeros(6)))
    with pytest.raises(RuntimeError, match="'zoo_policy_c' missing on a non-initial step"):
        policy(TensorDict(observation=torch.zeros(6), is_init=torch.tensor([False])))


def test_stochastic_sampling_is_seeded_and_scaled():
    arch = Architecture("mlp", 3, 2)
    flat = _random_flat(arch, np.random.default_rng(3))
    flat[-2:] = [np.log(0.5), np.log(2.0)]
    make = lambda seed: ZooMLPPolicy(flat, arch, deterministic=False, seed=seed)  # noqa: E731
    td = TensorDict(observation=torch.zeros(4000, 3), is_init=torch.ones(4000, 1, dtype=torch.bool),
                    batch_size=[4000])
    mean = ZooMLPPolicy(flat, arch)(td.clone())["action"]
    a1, a2, b = make(7)(td.clone())["action"], make(7)(td.clone())["action"], make(8)(td.clone())["action"]
    torch.testing.assert_close(a1, a2)
    assert not torch.allclose(a1, b)
    std = (a1 - mean).std(0)
    assert abs(std[0] - 0.5) < 0.03 and abs(std[1] - 2.0) < 0.1
    p = make(7)
    p.set_seed(8)
    torch.testing.assert_close(p(td.clone())["action"], b)


def test_build_checks_the_size():
    arch = Architecture("lstm", 137, 8)
    with pytest.raises(ValueError, match="have 100 floats; a LSTM policy with obs 137 and action 8 needs 299943"):
        build_zoo_policy(np.zeros(100, np.float32), arch)


# -- the published weights ---------------------------------------------------------------------------

@pytest.mark.zoo
@pytest.mark.parametrize("relpath, o, a", [
    ("sumo/ants/agent_parameters-v1.pkl", 137, 8),
    ("kick-and-defend/kicker/agent1_parameters-v2.pkl", 384, 17),
])
def test_lstm_policy_equals_numpy_on_real_weights(zoo_dir, relpath, o, a):
    flat = load_zoo_params(zoo_dir / relpath)
    policy = ZooLSTMPolicy(flat, Architecture("lstm", o, a), compute_value=True)
    ref = NumpyLSTMPolicy(flat, o, a)
    rng = np.random.default_rng(4)
    # Observations around the zoo's own normaliser, so the LSTM sees inputs like those it was trained on.
    obs = (ref.ob[0] + ref.ob[1] * rng.normal(0, 1, (20, 1, o)))
    acts, values, cs = _rollout(policy, obs, np.eye(20, 1, dtype=bool))
    a_ref, v_ref, c_ref = ref.run(obs[:, 0])
    np.testing.assert_allclose(acts[:, 0], a_ref, rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(values[:, 0], v_ref, rtol=1e-3, atol=1e-2)
    np.testing.assert_allclose(np.array([x[0] for x in cs]), c_ref, rtol=1e-3, atol=1e-4)


@pytest.mark.zoo
def test_mlp_policy_equals_numpy_on_real_weights(zoo_dir):
    flat = load_zoo_params(zoo_dir / "you-shall-not-pass" / "agent2_parameters-v1.pkl")
    policy = ZooMLPPolicy(flat, Architecture("mlp", 380, 17), compute_value=True)
    ref = NumpyMLPPolicy(flat, 380, 17)
    obs = ref.ob[0] + ref.ob[1] * np.random.default_rng(5).normal(0, 1, (8, 380))
    td = policy(TensorDict(observation=torch.as_tensor(obs, dtype=torch.float32),
                           is_init=torch.zeros(8, 1, dtype=torch.bool), batch_size=[8]))
    a, v = ref.run(obs)
    np.testing.assert_allclose(td["action"].numpy(), a, rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(td["state_value"][:, 0].numpy(), v, rtol=1e-3, atol=1e-2)
