"""The recurrent RL policy (sb3-contrib's RecurrentPPO with its LSTM policy) as a gridnav network:
the LSTM forward pass written out in torch from the saved tensors (nothing of sb3-contrib is
needed, or unpickled, to load and drive it), one step at a time with the hidden state carried
by the caller (per episode in gridnav.evaluate's lockstep loop).

Network (sb3-contrib's ``MlpLstmPolicy`` with its defaults: a separate critic LSTM, the features
extractor shared): observation -> the fixed transform of gridnav.rl.preprocess -> LSTM (``layers``
x ``lstm_hidden``) -> MLP ``hidden`` (tanh) -> 8 logits; the critic: the same transform ->
its own LSTM -> MLP ``hidden`` -> 1 value. The state of one row is (h, c), each
(layers, lstm_hidden); a new episode starts from zeros.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..errors import ConfigError
from .preprocess import ObsTransform

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


class LSTMStack(nn.Module):
    """``layers`` LSTM layers, parameters named and shaped as torch.nn.LSTM's
    (``weight_ih_l{k}`` (4H, in), ``weight_hh_l{k}`` (4H, H), ``bias_ih_l{k}``, ``bias_hh_l{k}``
    (4H,); gates in torch's order i, f, g, o), stepped one time step at a time."""

    def __init__(self, n_in: int, hidden: int, layers: int):
        super().__init__()
        self.n_in, self.hidden_size, self.layers = n_in, hidden, layers
        for k in range(layers):
            width = n_in if k == 0 else hidden
            self.register_parameter(f"weight_ih_l{k}", nn.Parameter(torch.zeros(4 * hidden, width)))
            self.register_parameter(f"weight_hh_l{k}", nn.Parameter(torch.zeros(4 * hidden, hidden)))
            self.register_parameter(f"bias_ih_l{k}", nn.Parameter(torch.zeros(4 * hidden)))
            self.register_parameter(f"bias_hh_l{k}", nn.Parameter(torch.zeros(4 * hidden)))

    def forward(self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor):
        """x (B, n_in), h and c (layers, B, H) -> output (B, H), new h, new c."""
        hs, cs = [], []
        for k in range(self.layers):
            gates = (x @ getattr(self, f"weight_ih_l{k}").T + getattr(self, f"bias_ih_l{k}")
                     + h[k] @ getattr(self, f"weight_hh_l{k}").T + getattr(self, f"bias_hh_l{k}"))
            i, f, g, o = gates.chunk(4, dim=1)
            ck = torch.sigmoid(f) * c[k] + torch.sigmoid(i) * torch.tanh(g)
            hk = torch.sigmoid(o) * torch.tanh(ck)
            hs.append(hk)
            cs.append(ck)
            x = hk
        return x, torch.stack(hs), torch.stack(cs)


def _mlp(n_in: int, hidden: tuple[int, ...], activation: str, n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    last = n_in
    for w in hidden:
        layers += [nn.Linear(last, w), ACTIVATIONS[activation]()]
        last = w
    layers.append(nn.Linear(last, n_out))
    return nn.Sequential(*layers)


def lstm_parameters(n_in: int, hidden: int, layers: int) -> int:
    """Weights of an :class:`LSTMStack` (for the size bound of a policy folder)."""
    return sum(4 * hidden * ((n_in if k == 0 else hidden) + hidden + 2) for k in range(layers))


class RecurrentPolicyNet(nn.Module):
    """Observation (float32, the env's vector) and the LSTM state -> 8 logits over the moves
    (the greedy move their argmax) and the next state; :meth:`value` the critic's estimate.
    ``masked``: the policy acts only among the moves its rays show legal (gridnav.rl.masking;
    applied by the gridnav Policy that drives it, which knows the episode's diagonal rule)."""

    kind = "discrete"
    squash = None
    n_out = 8

    def __init__(self, obs_dim: int, lstm_hidden: int, lstm_layers: int, hidden: tuple[int, ...],
                 activation: str = "tanh", transform: dict | None = None, masked: bool = False):
        super().__init__()
        spec = transform or {"offset": [0.0] * obs_dim, "scale": [1.0] * obs_dim, "kinds": ["linear"] * obs_dim}
        self.transform = ObsTransform(spec)
        n_in = self.transform.out_dim
        self.lstm_actor = LSTMStack(n_in, lstm_hidden, lstm_layers)
        self.pi = _mlp(lstm_hidden, hidden, activation, 8)
        self.lstm_critic = LSTMStack(n_in, lstm_hidden, lstm_layers)
        self.vf = _mlp(lstm_hidden, hidden, activation, 1)
        self.obs_dim, self.lstm_hidden, self.lstm_layers = obs_dim, lstm_hidden, lstm_layers
        self.hidden, self.activation, self.masked = tuple(hidden), activation, bool(masked)

    def initial_state(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Zero (h, c), each float32 (layers, n, lstm_hidden): the state at an episode's start."""
        z = np.zeros((self.lstm_layers, n, self.lstm_hidden), dtype=np.float32)
        return z, z.copy()

    def _x(self, obs) -> torch.Tensor:
        return self.transform(torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)))

    @staticmethod
    def _state(state):
        return tuple(torch.as_tensor(np.asarray(s, dtype=np.float32)) for s in state)

    @torch.no_grad()
    def step(self, obs, state) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """One step of the actor for a batch: obs (B, obs_dim), state (h, c) each (layers, B, H)
        -> logits (B, 8) float32, the next (h, c)."""
        h, c = self._state(state)
        out, h, c = self.lstm_actor(self._x(obs), h, c)
        return self.pi(out).numpy(), (h.numpy(), c.numpy())

    @torch.no_grad()
    def value(self, obs, state) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """One step of the critic: obs (B, obs_dim), its own state -> values (B,), the next state."""
        h, c = self._state(state)
        out, h, c = self.lstm_critic(self._x(obs), h, c)
        return self.vf(out)[:, 0].numpy(), (h.numpy(), c.numpy())

    def act(self, obs, state, legal: np.ndarray | None = None):
        """Greedy moves (int64) and the next state; ``legal`` (B, 8) bool: only among those."""
        logits, state = self.step(obs, state)
        if legal is not None:
            logits = np.where(legal, logits, -np.inf)
        return logits.argmax(axis=1).astype(np.int64), state


def recurrent_from_sb3(model, masked: bool = False) -> RecurrentPolicyNet:
    """The acting and value parts of a trained sb3-contrib RecurrentPPO model (``MlpLstmPolicy``
    with a separate critic LSTM) as a RecurrentPolicyNet with the very same weights."""
    pol = model.policy
    if pol.lstm_critic is None or pol.shared_lstm or not pol.share_features_extractor:
        raise ConfigError("policy", "a RecurrentPPO policy with a shared LSTM or no critic LSTM",
                          "sb3-contrib's MlpLstmPolicy defaults (a separate critic LSTM)")
    lstm = pol.lstm_actor
    if lstm.bias is False or lstm.batch_first or lstm.bidirectional or lstm.proj_size:
        raise ConfigError("policy", "an LSTM with other options", "torch.nn.LSTM's defaults")
    pi_lin = [m for m in pol.mlp_extractor.policy_net if isinstance(m, nn.Linear)]
    vf_lin = [m for m in pol.mlp_extractor.value_net if isinstance(m, nn.Linear)]
    hidden = tuple(m.out_features for m in pi_lin)
    if tuple(m.out_features for m in vf_lin) != hidden:
        raise ConfigError("net_arch", "other actor and critic widths", "one list for both")
    activation = "tanh" if isinstance(pol.activation_fn(), nn.Tanh) else "relu"
    tr = getattr(pol.features_extractor, "transform", None)
    net = RecurrentPolicyNet(int(pol.observation_space.shape[0]), lstm.hidden_size, lstm.num_layers, hidden,
                             activation, None if tr is None else tr.spec, masked)
    with torch.no_grad():
        for dst, src in ((net.lstm_actor, pol.lstm_actor), (net.lstm_critic, pol.lstm_critic)):
            for name, p in src.named_parameters():
                getattr(dst, name).copy_(p.detach().cpu())
        for dst, src in ((net.pi, pi_lin + [pol.action_net]), (net.vf, vf_lin + [pol.value_net])):
            for d, s in zip([m for m in dst if isinstance(m, nn.Linear)], src):
                d.weight.copy_(s.weight.detach().cpu())
                d.bias.copy_(s.bias.detach().cpu())
    return net.eval()
