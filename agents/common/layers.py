"""Network building blocks: image scaling, conv stacks with mlpconv layers (§2.2.3),
global pooling (§3.2), fully connected heads, a critic whose action enters at a chosen
hidden layer, and G actors evaluated as one grouped computation.

Speed notes (2-core CPU): conv stacks run in ``channels_last`` memory (oneDNN's
first-conv forward + weight gradient is 1.6x faster than in NCHW here, the whole stack
~10 %); the G actors are stacked weights ``(G, in, out)`` evaluated with one matmul +
``baddbmm`` per layer, not a Python loop; a critic's action-entry layer splits its
weight so the state part is computed once when the same states are paired with G
different actions.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Generic, Literal, TypeVar, cast, overload

import torch
import torch.nn.functional as F
from torch import nn

from agents.common.spec import IMAGE_SIZE, ObservationError

Pooling = Literal["avg", "max"]

M = TypeVar("M", bound=nn.Module)
ModuleT = TypeVar("ModuleT", bound=nn.Module)


class LayerList(nn.ModuleList, Generic[M]):
    """``nn.ModuleList`` whose items are all ``M``: indexing and iterating give an ``M``
    (torch types them as plain ``nn.Module``). Same parameters, names and behaviour."""

    def __init__(self, modules: Iterable[M] = ()) -> None:
        super().__init__(modules)

    @overload
    def __getitem__(self, idx: slice) -> LayerList[M]: ...
    @overload
    def __getitem__(self, idx: int) -> M: ...
    def __getitem__(self, idx: int | slice) -> M | LayerList[M]:
        return cast("M | LayerList[M]", super().__getitem__(idx))

    def __iter__(self) -> Iterator[M]:
        return cast(Iterator[M], super().__iter__())


def channels_last(module: ModuleT) -> ModuleT:
    """``module`` with its 4-d parameters in ``channels_last`` memory (in place)."""
    # torch's stubs for Module.to omit the memory_format keyword that Module.to accepts
    module.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    return module


def image_to_float(image: torch.Tensor | None, offset: float = 0.0) -> torch.Tensor:
    """uint8 ``(B, k, H, W)`` → float32 in [0, 1] minus ``offset``, channels_last: the one
    place images are scaled. ``offset`` 0.5 centres the pixels in [−0.5, 0.5].

    Reordering the (4x smaller) uint8 array to NHWC first and converting it contiguously
    is the fastest of the orders we measured on CPU (a strided uint8 → float32
    channels_last copy is ~3x slower). ``ObservationError`` if ``image`` is None (an
    image network fed an image-free observation).
    """
    if image is None:
        raise ObservationError("observation.image: expected uint8 (B, k, 64, 64), got None")
    nhwc = image.permute(0, 2, 3, 1).contiguous().float().mul_(1.0 / 255.0)
    if offset:
        nhwc.sub_(offset)
    return nhwc.permute(0, 3, 1, 2)


@dataclass(frozen=True)
class ConvSpec:
    """One layer of a conv stack: a plain conv or an mlpconv (conv + ``n`` 1×1 perceptrons)."""

    kind: Literal["conv", "mlpconv"]
    channels: int
    kernel: int
    stride: int


def conv_out_size(size: int, kernel: int, stride: int) -> int:
    """Spatial size after a conv without padding: ⌊(size − kernel)/stride⌋ + 1."""
    return (size - kernel) // stride + 1


class MlpConv(nn.Module):
    """mlpconv layer (§2.2.3, eq 2.16, Lin et al. 2014): a k×k conv followed by ``n``
    1×1 convs ("perceptrons") across channels, each with ReLU; n = 2 as in [23]."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int, stride: int, n: int = 2) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_ch, out_ch, kernel, stride)
        self.perceptrons = LayerList(nn.Conv2d(out_ch, out_ch, 1) for _ in range(n))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu_(self.conv(x))
        for p in self.perceptrons:
            x = F.relu_(p(x))
        return x

    if TYPE_CHECKING:  # what calling the module (hooks included) returns

        def __call__(self, x: torch.Tensor) -> torch.Tensor: ...


class ConvStack(nn.Module):
    """Convs and mlpconvs in sequence, ReLU after each, no padding."""

    def __init__(self, in_ch: int, layers: Sequence[ConvSpec], perceptrons: int = 2) -> None:
        super().__init__()
        mods: list[MlpConv | nn.Conv2d] = []
        size, ch = IMAGE_SIZE, in_ch
        for spec in layers:
            if spec.kind == "mlpconv":
                mods.append(MlpConv(ch, spec.channels, spec.kernel, spec.stride, perceptrons))
            else:
                mods.append(nn.Conv2d(ch, spec.channels, spec.kernel, spec.stride))
            size, ch = conv_out_size(size, spec.kernel, spec.stride), spec.channels
        self.layers = LayerList(mods)
        self.out_channels, self.out_size = ch, size
        channels_last(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x = layer(x) if isinstance(layer, MlpConv) else F.relu_(layer(x))
        return x

    if TYPE_CHECKING:

        def __call__(self, x: torch.Tensor) -> torch.Tensor: ...


def global_pool(maps: torch.Tensor, kind: Pooling) -> torch.Tensor:
    """Global average or max pooling: one value per feature map (§3.2)."""
    return maps.mean(dim=(2, 3)) if kind == "avg" else maps.amax(dim=(2, 3))


def flatten_maps(maps: torch.Tensor) -> torch.Tensor:
    """Flatten feature maps to a vector in (channel, row, column) order."""
    return maps.contiguous().flatten(1)


class SensorScale(nn.Module):
    """Divide sensors by fixed per-element scales (not learned, not exported)."""

    inv_scale: torch.Tensor

    def __init__(self, scale: Sequence[float]) -> None:
        super().__init__()
        self.register_buffer(
            "inv_scale", 1.0 / torch.tensor(scale, dtype=torch.float32), persistent=False
        )

    def forward(self, sensors: torch.Tensor) -> torch.Tensor:
        return sensors * self.inv_scale

    if TYPE_CHECKING:

        def __call__(self, sensors: torch.Tensor) -> torch.Tensor: ...


def init_output(layer: nn.Linear, bound: float) -> None:
    """Lillicrap's final-layer init: weights and biases uniform in [−bound, bound]."""
    nn.init.uniform_(layer.weight, -bound, bound)
    nn.init.uniform_(layer.bias, -bound, bound)


def he_init_(layers: Sequence[nn.Conv2d | nn.Linear]) -> None:
    """He et al. (2015) fan-in initialisation for layers a ReLU follows: weights normal
    with variance 2/fan_in, biases 0 — each layer keeps its input's signal variance.

    Lillicrap's rule (uniform ±1/√fan_in for weights and biases, PyTorch's default) has a
    sixth of that variance: through three convs and two FC layers the state's signal
    shrinks ~90× against biases of the same ±1/√fan_in, so most units are on or off by
    their bias alone — at initialisation only 10–30 % of h-DDPG's meta FC units were
    positive for any probe state (docs/REPRODUCTION.md)."""
    for layer in layers:
        nn.init.kaiming_normal_(layer.weight, mode="fan_in", nonlinearity="relu")
        if layer.bias is not None:
            nn.init.zeros_(layer.bias)


class Mlp(nn.Module):
    """Fully connected layers with ReLU between them (none after the last)."""

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int, out_init: float) -> None:
        super().__init__()
        dims = [in_dim, *hidden, out_dim]
        self.layers = LayerList(nn.Linear(a, b) for a, b in itertools.pairwise(dims))
        init_output(self.layers[-1], out_init)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers[:-1]:
            x = F.relu_(layer(x))
        out: torch.Tensor = self.layers[-1](x)
        return out

    if TYPE_CHECKING:

        def __call__(self, x: torch.Tensor) -> torch.Tensor: ...


class ActionCritic(nn.Module):
    """Q(features, action) → ``n_out`` values; the action enters hidden layer ``action_layer``
    (0 = with the state, 1 = the second layer as in Lillicrap et al. and §5.5).

    The action-entry layer's weight is one ``nn.Linear(in + action_dim, out)`` whose
    columns are split in ``forward``: the state part is computed once for ``(B, F)``
    features and broadcast against actions of shape ``(B, A)`` or ``(G, B, A)``.
    """

    def __init__(
        self,
        in_dim: int,
        action_dim: int,
        hidden: Sequence[int],
        n_out: int,
        *,
        action_layer: int,
        out_init: float,
    ) -> None:
        super().__init__()
        if not 0 <= action_layer < len(hidden):
            raise ValueError(f"action_layer {action_layer} outside 0..{len(hidden) - 1}")
        dims = [in_dim, *hidden]
        layers = []
        for i, (a, b) in enumerate(itertools.pairwise(dims)):
            layers.append(nn.Linear(a + (action_dim if i == action_layer else 0), b))
        self.layers = LayerList(layers)
        self.out = nn.Linear(dims[-1], n_out)
        init_output(self.out, out_init)
        self.action_layer, self.action_dim = action_layer, action_dim

    def hidden_layers(self, features: torch.Tensor, action: torch.Tensor) -> list[torch.Tensor]:
        """Every hidden layer's activation (after its ReLU), first to last; the layers from
        the action-entry one on have shape ``(*action.shape[:-1], H)``."""
        x, out = features, []
        for i, layer in enumerate(self.layers):
            if i == self.action_layer:
                w_state = layer.weight[:, : layer.in_features - self.action_dim]
                w_action = layer.weight[:, layer.in_features - self.action_dim :]
                x = F.linear(x, w_state, layer.bias) + F.linear(action, w_action)
            else:
                x = layer(x)
            x = F.relu_(x)
            out.append(x)
        return out

    def hidden(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Last hidden activation, shape ``(*action.shape[:-1], H)``."""
        return self.hidden_layers(features, action)[-1]

    def forward(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        q: torch.Tensor = self.out(self.hidden(features, action))
        return q

    if TYPE_CHECKING:

        def __call__(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor: ...

    def per_head(self, features: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Q_g(s, a_g) for every head g at its own action: ``actions`` (G, B, A) → (G, B).

        This is eq 4.3's "only one output neuron of the critic is activated" for actor g.
        """
        h = self.hidden(features, actions)  # (G, B, H)
        return torch.einsum("gbh,gh->gb", h, self.out.weight) + self.out.bias.unsqueeze(1)


class GroupedMlp(nn.Module):
    """G independent MLPs with identical shapes stored as stacked weights ``(G, in, out)``.

    All G are evaluated together — one matmul for the shared input, then one ``baddbmm``
    per layer — so 12 actors cost about as much as one wide one. Slice g of every weight
    belongs to MLP g alone; nothing mixes slices, so a loss of MLP g has exactly zero
    gradient on the other slices. Each slice is initialised like ``nn.Linear``.
    """

    def __init__(
        self, groups: int, in_dim: int, hidden: Sequence[int], out_dim: int, out_init: float
    ) -> None:
        super().__init__()
        dims = [in_dim, *hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for i, (a, b) in enumerate(itertools.pairwise(dims)):
            bound = out_init if i == len(dims) - 2 else 1.0 / math.sqrt(a)
            self.weights.append(nn.Parameter(torch.empty(groups, a, b).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(groups, b).uniform_(-bound, bound)))
        self.groups = groups

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Shared input ``(B, in)`` → ``(G, B, out)``."""
        w0: torch.Tensor = self.weights[0]
        b0: torch.Tensor = self.biases[0]
        g, a, b = w0.shape
        h = (x @ w0.permute(1, 0, 2).reshape(a, g * b)).view(-1, g, b).transpose(0, 1)
        h = h + b0.unsqueeze(1)
        for w, bias in zip(self.weights[1:], self.biases[1:], strict=True):
            h = torch.baddbmm(bias.unsqueeze(1), F.relu_(h), w)
        return h

    def forward_one(self, g: int, x: torch.Tensor) -> torch.Tensor:
        """MLP ``g`` alone on ``(B, in)`` → ``(B, out)`` (acting with one actor)."""
        h = x
        n = len(self.weights)
        for i, (w, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.addmm(bias[g], h, w[g])
            if i < n - 1:
                h = F.relu_(h)
        return h

    if TYPE_CHECKING:

        def __call__(self, x: torch.Tensor) -> torch.Tensor: ...


class LearnerNetworks(nn.Module):
    """A learner's networks: ``acting`` (what a policy runs; its weights are exported) and
    the critics beside it. Subclasses declare ``acting`` with their own acting type."""

    acting: nn.Module


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


Reduce = Literal["avg", "max", "flatten"]


class FeatureTrunk(nn.Module):
    """State → feature vector: conv stack → global pooling (proposed net, §3.2) or flatten
    (original CNN, §3.5) → concatenated with the scaled sensors (fusion, §3.3.2).

    In the image-free variant the features are the scaled sensors themselves and the
    heads that follow are the same fully connected layers.
    """

    def __init__(
        self,
        *,
        frame_stack: int,
        image: bool,
        sensor_dim: int,
        layers: Sequence[ConvSpec],
        reduce: Reduce,
        sensor_fusion: bool,
        sensor_scale: Sequence[float],
        perceptrons: int = 2,
        pixel_offset: float = 0.0,
    ) -> None:
        super().__init__()
        self.image, self.reduce, self.pixel_offset = image, reduce, pixel_offset
        self.sensor_fusion = sensor_fusion or not image
        self.sensors = SensorScale(sensor_scale)
        self.convs = ConvStack(frame_stack, layers, perceptrons) if image else None
        dim = 0
        if self.convs is not None:
            c, s = self.convs.out_channels, self.convs.out_size
            dim = c * s * s if reduce == "flatten" else c
        self.out_dim = dim + (sensor_dim if self.sensor_fusion else 0)

    def forward(self, image: torch.Tensor | None, sensors: torch.Tensor) -> torch.Tensor:
        parts = []
        if self.convs is not None:
            maps = self.convs(image_to_float(image, self.pixel_offset))
            parts.append(
                flatten_maps(maps) if self.reduce == "flatten" else global_pool(maps, self.reduce)
            )
        if self.sensor_fusion:
            parts.append(self.sensors(sensors))
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)

    if TYPE_CHECKING:

        def __call__(self, image: torch.Tensor | None, sensors: torch.Tensor) -> torch.Tensor: ...


def original_cnn_layers(channels: Sequence[int]) -> list[ConvSpec]:
    """DDPG's original convs (§3.5): 32×8×8/4, 64×4×4/2, 64×3×3/1."""
    c1, c2, c3 = channels
    return [ConvSpec("conv", c1, 8, 4), ConvSpec("conv", c2, 4, 2), ConvSpec("conv", c3, 3, 1)]


def proposed_layers(channels: Sequence[int]) -> list[ConvSpec]:
    """The proposed net (§3.5): the last conv replaced by an mlpconv of the same size."""
    c1, c2, c3 = channels
    return [ConvSpec("conv", c1, 8, 4), ConvSpec("conv", c2, 4, 2), ConvSpec("mlpconv", c3, 3, 1)]


def multi_ddpg_layers(channels: Sequence[int]) -> list[ConvSpec]:
    """multi-DDPG's convs (§4.4): mlpconv 32×8×8/4, conv 64×4×4/2, mlpconv 64×3×3/1."""
    c1, c2, c3 = channels
    return [
        ConvSpec("mlpconv", c1, 8, 4),
        ConvSpec("conv", c2, 4, 2),
        ConvSpec("mlpconv", c3, 3, 1),
    ]


def output_init(image: bool) -> float:
    """Lillicrap's final-layer init range: 3e-4 with pixels, 3e-3 for low-dimensional input."""
    return 3e-4 if image else 3e-3
