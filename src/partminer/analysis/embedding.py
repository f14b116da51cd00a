"""The tower network used for the part embedding f (Fig. ``fig:network_arc``, Table
``tab:network_param``) and, with other widths, for the face classifier g (Table
``tab:facenet_param``).

Each input feature group goes through its own stack of fully connected layers ("tower"); the
tower outputs are concatenated and go through shared fully connected layers. Weights use Glorot
(normalised) initialisation, biases zero, as Sec. 4.2 prescribes for f.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import nn

#: Table ``tab:network_param``: tower widths (fc1, fc2, fc3) of the part embedding f
PART_TOWERS: dict[str, tuple[int, ...]] = {
    "lfd": (128, 256, 256),
    "pca": (16, 32, 64),
    "com": (16, 64, 64),
    "diameter": (8, 32, 64),
    "area": (8, 32, 64),
}
#: shared layers after the concatenation (512): fc4, fc5, fc6
PART_HEAD: tuple[int, ...] = (256, 128, 64)

#: Table ``tab:facenet_param``: tower widths of the face network g
FACE_TOWERS: dict[str, tuple[int, ...]] = {
    "curvature": (32, 64, 64),
    "lpca": (64, 64, 64),
    "lvar": (32, 64, 64),
    "si": (128, 128, 128),
    "sc": (128, 128, 128),
    "dd": (32, 64, 64),
    "pp": (16, 32, 64),
    "pn": (16, 32, 64),
}
#: shared layers after the concatenation (640): fc4, fc5, fc6
FACE_HEAD: tuple[int, ...] = (256, 128, 128)


def _mlp(sizes: Sequence[int], last_activation: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        lin = nn.Linear(sizes[i], sizes[i + 1])
        nn.init.xavier_uniform_(lin.weight)
        nn.init.zeros_(lin.bias)
        layers.append(lin)
        if i < len(sizes) - 2 or last_activation:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class TowerNet(nn.Module):
    """Per-feature towers, concatenation, shared head.

    Parameters
    ----------
    input_dims : mapping str -> int
        Dimensionality of each input feature group.
    towers : mapping str -> tuple of int
        Widths of each group's tower (every key of ``input_dims`` must be present).
    head : tuple of int
        Widths of the shared layers after the concatenation. The last layer is linear (no
        activation): for f it is the embedding, for g the features fed to the softmax.
    final_activation : bool
        Apply a ReLU after the last head layer too.
    output_norm : float, optional
        Beyond the paper: scale every output row to this Euclidean norm (the embedding lives on
        a sphere of that radius). None: the plain last layer.
    linear_skip : bool
        Beyond the paper: add a linear map of the concatenated inputs to the output,
        ``forward(x) = head(towers(x)) + skip_scale · concat(x) @ skip_proj``. Both start at
        zero, so the network is the plain one until :meth:`set_linear_skip` fills them.
        ``skip_scale`` is a buffer (saved, never trained).
    skip_trainable : bool
        ``skip_proj`` is a trained parameter (True) or a fixed buffer (False); saved in the
        state dict either way.
    """

    def __init__(
        self,
        input_dims: Mapping[str, int],
        towers: Mapping[str, Sequence[int]],
        head: Sequence[int],
        final_activation: bool = False,
        output_norm: float | None = None,
        linear_skip: bool = False,
        skip_trainable: bool = False,
    ):
        super().__init__()
        if output_norm is not None and not output_norm > 0:
            raise ValueError(f"output_norm must be None or > 0, got {output_norm}")
        self.output_norm = None if output_norm is None else float(output_norm)
        missing = sorted(set(input_dims) - set(towers))
        if missing:
            raise ValueError(f"no tower widths for feature groups {missing}")
        self.keys = list(input_dims)
        self.input_dims = {k: int(v) for k, v in input_dims.items()}
        self.towers = nn.ModuleDict(
            {k: _mlp([self.input_dims[k], *towers[k]], last_activation=True) for k in self.keys}
        )
        concat = sum(int(towers[k][-1]) for k in self.keys)
        self.concat_dim = concat
        self.head = _mlp([concat, *head], last_activation=final_activation)
        self.out_dim = int(head[-1])
        self.linear_skip = bool(linear_skip)
        if self.linear_skip:
            n_in = sum(self.input_dims.values())
            proj = torch.zeros(n_in, self.out_dim)
            if skip_trainable:
                self.skip_proj = nn.Parameter(proj)
            else:
                self.register_buffer("skip_proj", proj)
            self.register_buffer("skip_scale", torch.zeros(()))

    def set_linear_skip(self, proj: torch.Tensor, scale: float) -> None:
        """Set the skip map: ``proj`` (sum of input dims, out_dim), in the order of
        :attr:`keys`, and the scalar ``scale``."""
        if not self.linear_skip:
            raise ValueError("this network was built without linear_skip")
        proj = torch.as_tensor(proj, dtype=torch.float32)
        if tuple(proj.shape) != tuple(self.skip_proj.shape):
            raise ValueError(f"skip projection must have shape {tuple(self.skip_proj.shape)}, "
                             f"got {tuple(proj.shape)}")
        with torch.no_grad():
            self.skip_proj.copy_(proj)
            self.skip_scale.fill_(float(scale))

    def skip(self, x: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The linear part alone, ``concat(x) @ skip_proj`` (before ``skip_scale``)."""
        return torch.cat([x[k] for k in self.keys], dim=1) @ self.skip_proj

    def forward(self, x: Mapping[str, torch.Tensor]) -> torch.Tensor:
        z = torch.cat([self.towers[k](x[k]) for k in self.keys], dim=1)
        out = self.head(z)
        if self.linear_skip:
            out = out + self.skip_scale * self.skip(x)
        if self.output_norm is not None:
            out = self.output_norm * nn.functional.normalize(out, p=2.0, dim=1)
        return out


def part_embedding(input_dims: Mapping[str, int], output_norm: float | None = None,
                   linear_skip: bool = False, skip_trainable: bool = False) -> TowerNet:
    """The embedding network f of App. A with the paper's widths (concat 512, output 64);
    ``output_norm`` (beyond the paper) puts the embedding on a sphere of that radius, and
    ``linear_skip`` (beyond the paper) adds a linear map of x to it (``skip_trainable``:
    trained with the network, else fixed)."""
    return TowerNet(input_dims, PART_TOWERS, PART_HEAD, output_norm=output_norm,
                    linear_skip=linear_skip, skip_trainable=skip_trainable)


def face_network(input_dims: Mapping[str, int]) -> TowerNet:
    """The face network g of App. B with the paper's widths (concat 640, output 128)."""
    return TowerNet(input_dims, FACE_TOWERS, FACE_HEAD, final_activation=True)
