"""The learned self-collision risk estimator E_phi (PyTorch).

Inputs (raw, unstandardized; the model standardizes them itself so that the exported ONNX
graph takes the same arrays the data set and the daemon hold):

* ``obs`` (B, D_obs) float32: ``[z (z_dim), ee (14), gripper (2)]`` with ``ee`` the two tool
  poses flattened arm by arm as ``[x, y, z (m), qx, qy, qz, qw]`` (left first) and
  ``gripper`` the two jaw joint states (m). ``D_obs = z_dim + 16``. With
  ``ModelConfig.joint_state`` the 14 joint positions (``left_joint1..6, right_joint1..6``
  (rad), ``left_joint7, right_joint7`` (m)) follow: ``D_obs = z_dim + 30``.
* ``actions`` (B, H, 14) float32: per step and arm ``[dx, dy, dz (m), rx, ry, rz (rad), jaw
  target (m)]``, left arm in columns 0-6.

Outputs: the risk logit (B,), the minimum distance over the horizon ``d_min_mm`` (B,) >= 0
(mm) and the time to first contact ``ttc_s`` (B,) >= 0 (s; the horizon duration when there
is none).

Architectures (`ModelConfig.arch`):

``transformer``
    Observation stream: the standardized obs vector -> a 2-layer MLP -> K observation tokens
    (K >= 4, each with a learned token embedding). Action stream: per step the standardized
    increment and the standardized running sum of increments (the displacement from the
    start pose) -> Linear -> H tokens, plus learned positional encodings and a projection of
    the proprio state (ee, gripper) shared by all steps. L layers of [pre-LN self-attention
    over the action tokens, pre-LN cross-attention from action tokens to the observation
    tokens, pre-LN SwiGLU feed-forward], dropout on every residual branch, then a final
    LayerNorm, mean pooling over the (valid) action tokens and three heads.
``mlp``
    The standardized obs vector and all H action feature rows, flattened, through an MLP
    (for small H): the paper's "MLP for small H".

Heads: ``risk`` a logit; ``d_min_mm = softplus(u) * d_scale``; ``ttc_s = softplus(v) *
ttc_scale`` with the scales (train-split standard deviations) stored as buffers, so the
network's raw outputs live in standardized units.

The horizon mask (``valid`` (B, H) bool, True = step used) implements the training
curriculum on shorter prefixes: masked steps are excluded from the self-attention keys and
from the pooling (transformer) or zeroed (mlp). Without a mask all H steps are used, which is
what the exported graph does.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "ModelConfig",
    "PRESETS",
    "RiskEstimator",
    "Standardizer",
    "CalibratedEstimator",
    "preset",
    "count_parameters",
]

#: Proprio dims: two tool poses (7 each) + two jaw states.
PROPRIO_DIM = 16
#: Action dims per step: per arm dx dy dz rx ry rz jaw.
ACTION_DIM = 14
#: Joint positions of both arms (6 arm joints + jaw each, rad / m), optional obs columns.
JOINT_DIM = 14


@dataclass
class ModelConfig:
    """Estimator hyper-parameters (stored in checkpoints and in the ONNX metadata)."""

    arch: str = "transformer"
    horizon: int = 16
    z_dim: int = 64
    width: int = 64
    depth: int = 2
    heads: int = 4
    obs_tokens: int = 4
    ffn_mult: float = 8.0 / 3.0
    dropout: float = 0.1
    head_hidden: int = 0
    mlp_hidden: int = 256
    mlp_layers: int = 3
    action_features: str = "delta+cumsum"
    joint_state: bool = False

    @property
    def proprio_dim(self) -> int:
        """ee (14) + gripper (2), and the 14 joint positions with ``joint_state``."""
        return PROPRIO_DIM + (JOINT_DIM if self.joint_state else 0)

    @property
    def obs_dim(self) -> int:
        return self.z_dim + self.proprio_dim

    @property
    def action_feature_dim(self) -> int:
        return ACTION_DIM * (2 if self.action_features == "delta+cumsum" else 1)

    def validate(self) -> None:
        if self.arch not in ("transformer", "mlp"):
            raise ValueError(f"arch must be 'transformer' or 'mlp', got {self.arch!r}")
        if self.action_features not in ("delta", "delta+cumsum"):
            raise ValueError(
                f"action_features must be 'delta' or 'delta+cumsum', got {self.action_features!r}"
            )
        if self.horizon < 1 or self.z_dim < 1:
            raise ValueError("horizon and z_dim must be positive")
        if self.arch == "transformer":
            if self.obs_tokens < 4:
                raise ValueError("obs_tokens must be >= 4 (cross-attention over a single key is a constant)")
            if self.width % self.heads:
                raise ValueError(f"width {self.width} is not a multiple of heads {self.heads}")
            if self.depth < 1:
                raise ValueError("depth must be >= 1")
        elif self.mlp_layers < 1 or self.mlp_hidden < 1:
            raise ValueError("mlp_layers and mlp_hidden must be positive")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


#: Named configurations. ``paper``: the paper's 4 layers x width 384 x 8 heads.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"arch": "transformer", "width": 384, "depth": 4, "heads": 8, "obs_tokens": 8},
    "t128": {"arch": "transformer", "width": 128, "depth": 2, "heads": 4, "obs_tokens": 4},
    "small": {"arch": "transformer", "width": 64, "depth": 2, "heads": 4, "obs_tokens": 4},
    "t32": {"arch": "transformer", "width": 32, "depth": 2, "heads": 4, "obs_tokens": 4},
    "mlp": {"arch": "mlp", "mlp_hidden": 256, "mlp_layers": 3},
    "mlp512": {"arch": "mlp", "mlp_hidden": 512, "mlp_layers": 3},
    "tiny": {"arch": "transformer", "width": 32, "depth": 1, "heads": 2, "obs_tokens": 4},
}


def preset(name: str, **overrides: Any) -> ModelConfig:
    """A `ModelConfig` from a preset name, with field overrides (None values ignored)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
    d = dict(PRESETS[name])
    d.update({k: v for k, v in overrides.items() if v is not None})
    cfg = ModelConfig.from_dict(d)
    cfg.validate()
    return cfg


class Standardizer(nn.Module):
    """Input standardization with statistics from the train split (buffers, so they are part
    of the state dict and of the exported graph). Quaternions are first put in the w >= 0
    hemisphere (q and -q are the same rotation)."""

    # the buffers registered in __init__
    obs_mean: torch.Tensor
    obs_std: torch.Tensor
    act_mean: torch.Tensor
    act_std: torch.Tensor
    cum_mean: torch.Tensor
    cum_std: torch.Tensor
    d_scale: torch.Tensor
    ttc_scale: torch.Tensor

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.z_dim = cfg.z_dim
        self.cumsum = cfg.action_features == "delta+cumsum"
        self.register_buffer("obs_mean", torch.zeros(cfg.obs_dim))
        self.register_buffer("obs_std", torch.ones(cfg.obs_dim))
        self.register_buffer("act_mean", torch.zeros(ACTION_DIM))
        self.register_buffer("act_std", torch.ones(ACTION_DIM))
        self.register_buffer("cum_mean", torch.zeros(cfg.horizon, ACTION_DIM))
        self.register_buffer("cum_std", torch.ones(cfg.horizon, ACTION_DIM))
        self.register_buffer("d_scale", torch.tensor(50.0))
        self.register_buffer("ttc_scale", torch.tensor(0.5))

    def canonical_obs(self, obs: torch.Tensor) -> torch.Tensor:
        """obs with each tool quaternion flipped to qw >= 0."""
        z0 = self.z_dim
        z = obs[:, :z0]
        left = obs[:, z0 : z0 + 7]
        right = obs[:, z0 + 7 : z0 + 14]
        rest = obs[:, z0 + 14 :]
        one = torch.ones_like(left[:, 6:7])
        sl = torch.where(left[:, 6:7] < 0, -one, one)
        sr = torch.where(right[:, 6:7] < 0, -one, one)
        left = torch.cat([left[:, :3], left[:, 3:7] * sl], 1)
        right = torch.cat([right[:, :3], right[:, 3:7] * sr], 1)
        return torch.cat([z, left, right, rest], 1)

    def obs(self, obs: torch.Tensor) -> torch.Tensor:
        return (self.canonical_obs(obs) - self.obs_mean) / self.obs_std

    def actions(self, actions: torch.Tensor) -> torch.Tensor:
        """(B, H, F) action features: the standardized increments, and (``delta+cumsum``)
        the standardized running sums of all 14 columns along the horizon (for the motion
        columns the displacement from the start pose; for the jaw-target columns redundant
        but harmless)."""
        a = (actions - self.act_mean) / self.act_std
        if not self.cumsum:
            return a
        c = torch.cumsum(actions, dim=1)
        c = (c - self.cum_mean) / self.cum_std
        return torch.cat([a, c], dim=2)

    @torch.no_grad()
    def fit(
        self, obs: torch.Tensor, actions: torch.Tensor, d_min_mm: torch.Tensor, ttc_s: torch.Tensor
    ) -> None:
        """Statistics from (a sample of) the train split: obs (N, D_obs), actions (N, H, 14),
        the clipped d_min (mm) and ttc (s) targets."""
        o = self.canonical_obs(obs.double())
        self.obs_mean.copy_(o.mean(0).float())
        self.obs_std.copy_(_safe_std(o.std(0)).float())
        a = actions.double()
        self.act_mean.copy_(a.mean((0, 1)).float())
        self.act_std.copy_(_safe_std(a.std((0, 1))).float())
        c = torch.cumsum(a, dim=1)
        self.cum_mean.copy_(c.mean(0).float())
        self.cum_std.copy_(_safe_std(c.std(0)).float())
        self.d_scale.copy_(torch.clamp(d_min_mm.double().std(), min=1.0).float())
        self.ttc_scale.copy_(torch.clamp(ttc_s.double().std(), min=1e-2).float())

    def to_dict(self) -> dict[str, Any]:
        """The statistics as plain lists (for the ONNX metadata)."""
        return {
            "obs_mean": self.obs_mean.tolist(),
            "obs_std": self.obs_std.tolist(),
            "act_mean": self.act_mean.tolist(),
            "act_std": self.act_std.tolist(),
            "cum_mean": self.cum_mean.tolist(),
            "cum_std": self.cum_std.tolist(),
            "d_scale_mm": float(self.d_scale),
            "ttc_scale_s": float(self.ttc_scale),
        }


def _safe_std(s: torch.Tensor) -> torch.Tensor:
    return torch.where(s < 1e-6, torch.ones_like(s), s)


class Attention(nn.Module):
    """Multi-head attention written out with plain matmuls (exports to a small ONNX graph)."""

    def __init__(self, width: int, heads: int, dropout: float, cross: bool):
        super().__init__()
        self.h = heads
        self.dh = width // heads
        self.cross = cross
        if cross:
            self.q = nn.Linear(width, width)
            self.kv = nn.Linear(width, 2 * width)
        else:
            self.qkv = nn.Linear(width, 3 * width)
        self.out = nn.Linear(width, width)
        self.drop = nn.Dropout(dropout)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        b, t, _ = x.shape
        return x.reshape(b, t, self.h, self.dh).transpose(1, 2)

    def forward(
        self, x: torch.Tensor, mem: torch.Tensor | None = None, key_bias: torch.Tensor | None = None
    ) -> torch.Tensor:
        b, t, w = x.shape
        if self.cross:
            assert mem is not None
            q = self.q(x)
            k, v = self.kv(mem).chunk(2, dim=-1)
        else:
            q, k, v = self.qkv(x).chunk(3, dim=-1)
        q, k, v = self._split(q), self._split(k), self._split(v)
        att = torch.matmul(q, k.transpose(-1, -2)) * (1.0 / math.sqrt(self.dh))
        if key_bias is not None:
            att = att + key_bias
        att = self.drop(torch.softmax(att, dim=-1))
        y = torch.matmul(att, v).transpose(1, 2).reshape(b, t, w)
        return self.out(y)


class SwiGLU(nn.Module):
    """Gated feed-forward block: W2 (silu(W1 x) * W3 x)."""

    def __init__(self, width: int, hidden: int, dropout: float):
        super().__init__()
        self.w13 = nn.Linear(width, 2 * hidden)
        self.w2 = nn.Linear(hidden, width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a, g = self.w13(x).chunk(2, dim=-1)
        return self.w2(self.drop(F.silu(a) * g))


class Block(nn.Module):
    """[pre-LN self-attention, pre-LN cross-attention to the observation tokens, pre-LN
    SwiGLU], each a residual branch with dropout."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        w = cfg.width
        hidden = max(8, int(round(w * cfg.ffn_mult / 8.0)) * 8)
        self.ln_sa = nn.LayerNorm(w)
        self.sa = Attention(w, cfg.heads, cfg.dropout, cross=False)
        self.ln_ca = nn.LayerNorm(w)
        self.ln_mem = nn.LayerNorm(w)
        self.ca = Attention(w, cfg.heads, cfg.dropout, cross=True)
        self.ln_ff = nn.LayerNorm(w)
        self.ff = SwiGLU(w, hidden, cfg.dropout)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor, mem: torch.Tensor, key_bias: torch.Tensor | None) -> torch.Tensor:
        x = x + self.drop(self.sa(self.ln_sa(x), key_bias=key_bias))
        x = x + self.drop(self.ca(self.ln_ca(x), mem=self.ln_mem(mem)))
        x = x + self.drop(self.ff(self.ln_ff(x)))
        return x


def _head(width: int, hidden: int) -> nn.Module:
    if hidden <= 0:
        return nn.Linear(width, 1)
    return nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, 1))


class RiskEstimator(nn.Module):
    """E_phi: (obs, actions[, valid]) -> (risk logit, d_min_mm, ttc_s), each (B,)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.std = Standardizer(cfg)
        #: Training-time regularization of the visual code (standardized units): Gaussian
        #: noise of this std on z, and the share of samples whose z is replaced by the mean.
        self.z_noise = 0.0
        self.z_dropout = 0.0
        fa = cfg.action_feature_dim
        if cfg.arch == "transformer":
            w = cfg.width
            k = cfg.obs_tokens
            self.obs_proj = nn.Sequential(nn.Linear(cfg.obs_dim, w), nn.GELU(), nn.Linear(w, k * w))
            self.obs_embed = nn.Parameter(torch.zeros(k, w))
            self.act_proj = nn.Linear(fa, w)
            self.proprio_proj = nn.Linear(cfg.proprio_dim, w)
            self.pos = nn.Parameter(torch.zeros(cfg.horizon, w))
            self.blocks = nn.ModuleList([Block(cfg) for _ in range(cfg.depth)])
            self.ln_out = nn.LayerNorm(w)
            feat = w
            head_hidden = cfg.head_hidden if cfg.head_hidden > 0 else w
            nn.init.normal_(self.obs_embed, std=0.02)
            nn.init.normal_(self.pos, std=0.02)
        else:
            layers: list[nn.Module] = []
            d_in = cfg.obs_dim + cfg.horizon * fa
            for _ in range(cfg.mlp_layers):
                layers += [nn.Linear(d_in, cfg.mlp_hidden), nn.GELU(), nn.Dropout(cfg.dropout)]
                d_in = cfg.mlp_hidden
            self.mlp = nn.Sequential(*layers)
            self.ln_out = nn.LayerNorm(d_in)
            feat = d_in
            head_hidden = cfg.head_hidden
        self.risk_head = _head(feat, head_hidden)
        self.d_head = _head(feat, head_hidden)
        self.ttc_head = _head(feat, head_hidden)

    def _regularize_z(self, o: torch.Tensor) -> torch.Tensor:
        z0 = self.cfg.z_dim
        z = o[:, :z0]
        if self.z_noise > 0:
            z = z + torch.randn_like(z) * self.z_noise
        if self.z_dropout > 0:
            keep = (torch.rand(z.shape[0], 1, device=z.device) >= self.z_dropout).to(z.dtype)
            z = z * keep
        return torch.cat([z, o[:, z0:]], dim=1)

    def features(
        self, obs: torch.Tensor, actions: torch.Tensor, valid: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The pooled representation (B, width)."""
        cfg = self.cfg
        o = self.std.obs(obs)
        a = self.std.actions(actions)
        if self.training and (self.z_noise > 0 or self.z_dropout > 0):
            o = self._regularize_z(o)
        if cfg.arch == "mlp":
            if valid is not None:
                a = a * valid.unsqueeze(-1).to(a.dtype)
            x = torch.cat([o, a.reshape(a.shape[0], -1)], dim=1)
            return self.ln_out(self.mlp(x))
        b = o.shape[0]
        mem = self.obs_proj(o).reshape(b, cfg.obs_tokens, cfg.width) + self.obs_embed
        proprio = o[:, cfg.z_dim :]
        x = self.act_proj(a) + self.pos + self.proprio_proj(proprio).unsqueeze(1)
        key_bias = None
        if valid is not None:
            key_bias = torch.zeros(valid.shape, dtype=x.dtype, device=x.device).masked_fill(~valid, -1e9)
            key_bias = key_bias[:, None, None, :]
        for blk in self.blocks:
            x = blk(x, mem, key_bias)
        x = self.ln_out(x)
        if valid is None:
            return x.mean(dim=1)
        m = valid.unsqueeze(-1).to(x.dtype)
        return (x * m).sum(1) / m.sum(1).clamp(min=1.0)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor, valid: torch.Tensor | None = None):
        f = self.features(obs, actions, valid)
        logit = self.risk_head(f).squeeze(-1)
        d = F.softplus(self.d_head(f).squeeze(-1)) * self.std.d_scale
        t = F.softplus(self.ttc_head(f).squeeze(-1)) * self.std.ttc_scale
        return logit, d, t


class CalibratedEstimator(nn.Module):
    """What is exported: risk = sigmoid(logit / T + b) (b = 0 for pure temperature
    scaling), d_min_mm, ttc_s."""

    # the buffers registered in __init__
    inv_t: torch.Tensor
    bias: torch.Tensor

    def __init__(self, model: RiskEstimator, temperature: float, bias: float = 0.0):
        super().__init__()
        self.model = model
        self.register_buffer("inv_t", torch.tensor(1.0 / float(temperature)))
        self.register_buffer("bias", torch.tensor(float(bias)))

    def forward(self, obs: torch.Tensor, actions: torch.Tensor):
        logit, d, t = self.model(obs, actions)
        return torch.sigmoid(logit * self.inv_t + self.bias), d, t


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
