"""The object's radiance field: multi-resolution tri-plane features + a tiny MLP -> density and colour.

Why tri-planes (measured on the 2-core CPU, 16k points, forward + backward): 2D `grid_sample` on three
axis-aligned planes costs ~10 ms with a 32-wide MLP, against ~85 ms for a pure-torch hash grid and ~120 ms for a
dense 3D grid (3D `grid_sample` is single-threaded on CPU); inference runs at ~5-6 M points/s. Colour is
view-independent by default (`sh_degree=0`): the lab's diffuse scans gain nothing measurable from view dependence
and the direction input would cost speed; `sh_degree=1` adds a first-order spherical-harmonics term.
"""

from __future__ import annotations

import dataclasses
import torch
import torch.nn.functional as F
from torch import nn

_SH_C0 = 0.28209479177387814
_SH_C1 = 0.4886025119029199


@dataclasses.dataclass(frozen=True)
class FieldSpec:
    """Architecture of `TriPlaneField`; stored in the checkpoint's config.json."""

    resolutions: tuple[int, ...] = (32, 64, 128, 256)
    channels: int = 4
    hidden: int = 32
    sh_degree: int = 0

    def __post_init__(self) -> None:
        if not self.resolutions or any(r < 2 for r in self.resolutions):
            raise ValueError(f"FieldSpec.resolutions must be a non-empty list of sizes >= 2, got {self.resolutions}")
        if self.channels < 1 or self.hidden < 1:
            raise ValueError(f"FieldSpec: channels and hidden must be >= 1, got {self.channels}, {self.hidden}")
        if self.sh_degree not in (0, 1):
            raise ValueError(f"FieldSpec.sh_degree must be 0 (view-independent) or 1, got {self.sh_degree}")

    def to_dict(self) -> dict:
        return {"resolutions": list(self.resolutions), "channels": self.channels, "hidden": self.hidden,
                "sh_degree": self.sh_degree}

    @staticmethod
    def from_dict(d: dict) -> "FieldSpec":
        return FieldSpec(tuple(int(r) for r in d["resolutions"]), int(d["channels"]), int(d["hidden"]),
                         int(d["sh_degree"]))


class TriPlaneField(nn.Module):
    """Density and colour at points of the object frame, zero density outside the field box.

    The box [box_min, box_max] (metres, object frame) is inscribed in a cube that the planes cover; density is
    `exp(raw) / cell` with `cell` the finest plane's cell size, so a unit raw value is opaque over one cell.
    """

    def __init__(self, spec: FieldSpec, box_min: torch.Tensor, box_max: torch.Tensor) -> None:
        super().__init__()
        self.spec = spec
        self.register_buffer("box_min", torch.as_tensor(box_min, dtype=torch.float32).clone())
        self.register_buffer("box_max", torch.as_tensor(box_max, dtype=torch.float32).clone())
        self.planes = nn.ParameterList(
            [nn.Parameter(0.1 * torch.randn(3, spec.channels, r, r)) for r in spec.resolutions])
        n_in = 3 * spec.channels * len(spec.resolutions)
        self.n_colour = 3 * (spec.sh_degree + 1) ** 2
        self.mlp = nn.Sequential(nn.Linear(n_in, spec.hidden), nn.ReLU(), nn.Linear(spec.hidden, 1 + self.n_colour))
        with torch.no_grad():
            self.mlp[-1].bias[0] = -5.0  # start nearly transparent (optical depth ~0.007 per cell)
        self.register_buffer("level_weights", torch.ones(len(spec.resolutions)))

    @property
    def cube_half(self) -> torch.Tensor:
        return 0.5 * (self.box_max - self.box_min).max()

    @property
    def cell(self) -> float:
        return float(2 * self.cube_half) / max(self.spec.resolutions)

    def shift(self, offset: torch.Tensor) -> None:
        """Move the field rigidly by `offset` [3] (re-expressing it in a translated frame)."""
        with torch.no_grad():
            self.box_min += offset.to(self.box_min)
            self.box_max += offset.to(self.box_max)

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        """Object-frame points [..., 3] -> plane coordinates in [-1, 1]^3."""
        centre = 0.5 * (self.box_min + self.box_max)
        return (x - centre) / self.cube_half

    def inside(self, x: torch.Tensor) -> torch.Tensor:
        return ((x >= self.box_min) & (x <= self.box_max)).all(dim=-1)

    def features(self, xn: torch.Tensor) -> torch.Tensor:
        """xn [N, 3] in [-1, 1] -> features [N, 3 * channels * levels]."""
        g = torch.stack([xn[:, [0, 1]], xn[:, [0, 2]], xn[:, [1, 2]]], dim=0)[:, None]  # [3, 1, N, 2]
        feats = []
        for w, p in zip(self.level_weights, self.planes):
            f = F.grid_sample(p, g, mode="bilinear", padding_mode="border", align_corners=False)  # [3, C, 1, N]
            feats.append(w * f[:, :, 0].permute(2, 0, 1).reshape(xn.shape[0], -1))
        return torch.cat(feats, dim=-1)

    def hidden_reference(self, xn: torch.Tensor) -> torch.Tensor:
        """Slow reference of `_hidden`: pre-activation of the MLP's hidden layer [N, hidden]."""
        return self.mlp[0](self.features(xn))

    def _hidden(self, xn: torch.Tensor) -> torch.Tensor:
        """Hidden-layer pre-activation, transposed [hidden, N]: the [3C, N] plane samples of every level, as they
        come out of grid_sample (no permute), stacked into one [3CL, N] operand of a single matrix product (four
        products with K = 3C = 12 took ~1.5x as long as one product plus the concatenation, on the AVX2 CPU)."""
        n = xn.shape[0]
        g = xn[:, [0, 1, 0, 2, 1, 2]].view(n, 3, 2).transpose(0, 1)[:, None]  # [3, 1, N, 2]: (x,y), (x,z), (y,z)
        f = torch.cat([F.grid_sample(p, g, mode="bilinear", padding_mode="border", align_corners=False).view(-1, n)
                       for p in self.planes])
        lin = self.mlp[0]
        w = lin.weight * self.level_weights.repeat_interleave(3 * self.spec.channels)
        return torch.addmm(lin.bias[:, None], w, f)

    def forward(self, x: torch.Tensor, dirs: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """x [N, 3] object frame (metres), dirs [N, 3] unit view directions (used when sh_degree > 0).
        Returns sigma [N] (per metre, 0 outside the box) and rgb [N, 3] in [0, 1]."""
        out_l = self.mlp[2]
        out = torch.addmm(out_l.bias[:, None], out_l.weight, torch.relu(self._hidden(self.normalise(x))))  # [K, N]
        sigma = torch.exp(out[0].clamp(max=15.0)) / self.cell
        sigma = torch.where(self.inside(x), sigma, torch.zeros_like(sigma))
        c = out[1:].T.reshape(-1, 3, self.n_colour // 3)
        if self.spec.sh_degree == 0 or dirs is None:
            raw = c[:, :, 0] * _SH_C0
        else:
            basis = torch.stack([torch.full_like(dirs[:, 0], _SH_C0), -_SH_C1 * dirs[:, 1], _SH_C1 * dirs[:, 2],
                                 -_SH_C1 * dirs[:, 0]], dim=-1)  # [N, 4]
            raw = (c * basis[:, None, :]).sum(-1)
        return sigma, torch.sigmoid(raw)

    def set_progress(self, progress: float, coarse_to_fine: float) -> None:
        """Coarse-to-fine: over the first `coarse_to_fine` fraction of training the finer levels fade in."""
        n = len(self.spec.resolutions)
        if coarse_to_fine <= 0:
            self.level_weights.fill_(1.0)
            return
        a = min(1.0, progress / coarse_to_fine) * (n - 1) + 1.0  # 1 .. n levels on
        lv = torch.arange(n, dtype=torch.float32, device=self.level_weights.device)
        self.level_weights.copy_((a - lv).clamp(0.0, 1.0))


def num_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())

