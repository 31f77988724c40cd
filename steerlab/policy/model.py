"""The tiny steerable policy network: a command-conditioned CNN giving 7 x 256 action-bin logits.

Architecture (``ModelConfig`` holds every size):

* **Command encoder.** Token embeddings; coordinate tokens also get Fourier features of
  their value and an x/y role embedding (`CoordinateTokens`), so ``[144, 123]`` carries its
  numbers, not just two arbitrary symbols. A small pre-norm transformer; masked mean pooling.
* **Coordinate grounding.** Two CoordConv channels (pixel x, y in [-1, 1]) and two
  *command-point* channels: every ``[x, y]`` in the command is drawn as a Gaussian bump at
  its place in the image (one channel with all points, one weighted by their order so a
  trace has a direction). Points and image pixels thus share one frame before any learning.
* **Image encoder.** A strided CNN whose blocks are FiLM-modulated by the pooled command
  (`FiLMTrunk`, shared with the reasoner), down to a small grid (4 x 4 for a 64 x 64 input)
  that is *flattened*, not pooled, so the head still knows where each feature is: where the
  gripper, the object and the pointed spot lie is what the action depends on, and an
  average-pooled trunk leaves the head to find it again.
* **Keypoints.** A spatial softmax on the stride-4 map (16 x 16) gives the expected image
  position of the gripper, the current subtask's object and its target, the place the object
  is going (`steerlab.policy.frames.KEYPOINTS`, `frame_keypoints`); training supervises them
  with the sim's pixel truth (an auxiliary loss: a dense "where is it" signal that a few
  minutes of CPU behavioural cloning alone does not find) and the head reads them. On a
  share of the training frames the head reads the *true* keypoints instead (``head_points``,
  `steerlab.policy.TrainConfig.keypoint_forcing`): trained on its own early, poor keypoints
  only, the head learns to look past them.
* **Geometry.** A small MLP on the keypoints, the state and the lifted positions alone: where
  the object lies relative to where the hand is is the quantity behind most actions, and
  among the thousands of grid features a plain linear layer is slow to pick those 13 numbers
  out.
* **Calibrated camera** (``use_camera=True``). Bridge's camera is fixed and its pose is
  published, so the network holds it (buffers saved with the weights, `set_camera`) and
  lifts the object and target keypoints onto their table planes: their positions
  *relative to the tool* in metres, from the keypoints and the state, with no learning
  in between. Without it the head has to learn the camera's perspective from the
  demonstrations, and what it gets wrong there stops the hand beside an object whose
  keypoint it found.
* **Grasp axis** (``use_grasp_axis=True``). The features under the object keypoint's heat map
  (a glimpse of the object) give the axis the fingers will close across, as ``(cos 2φ, sin 2φ)``
  of the tool yaw φ at the next grasp (`steerlab.policy.frames.frame_grasp_yaw` supervises it),
  and the head reads the turn that lines the fingers up from the state's yaw (`grasp_turn`).
  Without it the policy turned the hand for a spoon or an eggplant about as often the wrong
  way as the right one, and the open fingers then landed on the object instead of around it.
* **Head.** An MLP on [flattened grid, keypoints, geometry, pooled command (, state, lifted
  positions, grasp turn)], then the seven action dimensions one after another, as OpenVLA's
  autoregressive action tokens are (`ActionHead`): each dimension's 256 logits also see the
  bins picked for the dimensions before it, so the picks form one action. (Seven independent
  arg-maxes of a frame where the expert sometimes still travels and sometimes already
  descends give "travel 0, descend 0": the arm stands still, sees the same frame, and
  stays.) The
  gripper is decided *first* (``decision_order``), unlike OpenVLA's token order: last, it
  was picked after the arm's "descend a little more", and given a descent the demos
  always keep the hand open, so the policy sat at grasp height and never closed.

The head also reads the **previous action** (``use_last_action=True``): the one action of
history that tells the phases a single frame confuses apart. Low over an object with the
hand open is "close next" after a descent and "go on up" after a release; holding the
object at carry height is "fly to the target" after a lift and "descend" at the target.
Without it the policy bobbed up and down at exactly these frames. Training feeds the
demonstration's previous step (blanked to `REST_ACTION` on a share of frames, against
copying it); `Policy.act` its own last command.

The normalised 7-D state (tool pose and gripper opening) is fed to the head by default
(``use_state=True``), unlike the paper's 7B policies. Ours sees a 64 x 64 image rendered
without shadows, where the tool's height and whether the fingers are shut are a pixel or
two, and the state gives the head both directly (``use_state=False`` keeps the image-only
variant, for measuring the choice).

Taught in notebook 03_training_a_steerable_policy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from steerlab.conventions import COORD_MAX, pixels_to_unit, unit_to_pixels
from steerlab.policy.tokens import ACTION_DIM, COORD_OFFSET, NUM_BINS, NUM_COORDS
from steerlab.sim.scene import policy_camera

NUM_KEYPOINTS = 3  # gripper, object, target: `steerlab.policy.frames.KEYPOINTS`
OBJECT_KEYPOINT = 1  # the keypoint whose heat map the grasp axis glimpses
AXIS_HIDDEN = 64  # width of the grasp-axis MLP
GEOMETRY_DIM = 128  # width of the keypoints + state MLP
#: heights (m) of the planes the object and target keypoints are lifted onto
#: (`SteerablePolicyNet.lift`): graspable objects' centres rest 1.8-2.1 cm above the table,
#: the targets' 0.3-2 cm
KEYPOINT_HEIGHTS = (0.02, 0.01)
RELATIVE_SCALE = 0.1  # m: lifted keypoint minus tool position is fed in units of 10 cm
GRIPPER = ACTION_DIM - 1  # index of the gripper in an action
#: how `ActionHead.decode` turns an arm dimension's distribution into a bin: drawn, or its mean
ARM_DECODINGS = ("mean", "draw")


@dataclass
class ModelConfig:
    """Sizes of `SteerablePolicyNet`.

    vocab_size, max_len: from the `CommandTokenizer`.
    image_size: square input side in pixels (images are resized to it).
    text_dim, text_layers, text_heads: command transformer width, depth, heads.
    channels: CNN widths; the first is a stride-2 5x5 stem, then 3x3 blocks whose
        ``strides`` give their strides. The last map, ``image_size / (2 * prod(strides))``
        on a side, is flattened into the head.
    hidden: head MLP width. dropout: in the head (the command transformer has none: its
        random masks would slow every CPU training step).
    max_points: command points drawn into the point channels (extra ones are ignored).
    point_sigma: Gaussian radius of a drawn point in normalised image units ([-1, 1] wide).
    use_state: feed the normalised 7-D state to the head.
    use_last_action: feed the normalised previous 7-D action to the head.
    use_camera: lift the object and target keypoints through the calibrated camera to
        positions relative to the tool (needs ``use_state``; `SteerablePolicyNet.set_camera`).
    decision_order: the order `ActionHead` decides the 7 action dimensions in (0..5 the arm
        deltas dx .. dyaw, 6 the gripper).
    use_grasp_axis: predict the grasp axis from a glimpse of the object and feed the head the
        turn to it (needs ``use_state``: the tool's yaw).
    """

    vocab_size: int
    max_len: int
    image_size: int = 64
    text_dim: int = 128
    text_layers: int = 2
    text_heads: int = 4
    channels: tuple[int, ...] = (32, 64, 128, 128)
    strides: tuple[int, ...] = (2, 2, 2)
    hidden: int = 512
    dropout: float = 0.1
    max_points: int = 16
    point_sigma: float = 0.06
    use_state: bool = True
    use_last_action: bool = True
    use_camera: bool = True
    decision_order: tuple[int, ...] = (6, 2, 0, 1, 3, 4, 5)
    use_grasp_axis: bool = True

    def __post_init__(self):
        self.channels = tuple(int(c) for c in self.channels)
        self.strides = tuple(int(s) for s in self.strides)
        self.decision_order = tuple(int(d) for d in self.decision_order)
        if sorted(self.decision_order) != list(range(ACTION_DIM)):
            raise ValueError(
                f"ModelConfig: decision_order must order 0..6 once each, got {self.decision_order}"
            )
        if len(self.channels) < 2:
            raise ValueError("ModelConfig: channels needs a stem and at least one block")
        if len(self.strides) != len(self.channels) - 1:
            raise ValueError(
                f"ModelConfig: {len(self.channels)} channels need {len(self.channels) - 1} strides"
            )
        if self.image_size < 16 or self.vocab_size <= COORD_OFFSET + COORD_MAX or self.max_len < 1:
            raise ValueError(
                f"ModelConfig: bad sizes image_size={self.image_size} vocab_size={self.vocab_size}"
            )
        if self.image_size % (2 * math.prod(self.strides)):
            raise ValueError(
                f"ModelConfig: image_size {self.image_size} is not divisible by the total stride "
                f"{2 * math.prod(self.strides)}"
            )
        if self.max_points < 1:
            raise ValueError("ModelConfig: max_points must be >= 1")
        if self.use_camera and not self.use_state:
            raise ValueError("ModelConfig: use_camera needs use_state (the tool position)")
        if self.use_grasp_axis and not self.use_state:
            raise ValueError("ModelConfig: use_grasp_axis needs use_state (the tool's yaw)")
        if self.text_dim % self.text_heads:
            raise ValueError("ModelConfig: text_dim must be divisible by text_heads")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["channels"], d["strides"] = list(self.channels), list(self.strides)
        d["decision_order"] = list(self.decision_order)
        return d


def prepare_images(images: np.ndarray | torch.Tensor, size: int) -> torch.Tensor:
    """``(H, W, 3)`` or ``(N, H, W, 3)`` uint8 RGB -> ``(N, 3, size, size)`` uint8, antialiased
    resize.

    Training frames and `Policy.act` both go through this, so they see identical pixels.
    """
    if isinstance(images, np.ndarray):
        images = torch.from_numpy(np.ascontiguousarray(images))
    images = torch.as_tensor(images)
    if images.dtype != torch.uint8:
        raise ValueError(f"images must be uint8 RGB, got dtype {images.dtype}")
    if images.ndim == 3:
        images = images[None]
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(
            f"images must have shape (H, W, 3) or (N, H, W, 3), got {tuple(images.shape)}"
        )
    x = images.permute(0, 3, 1, 2)
    if x.shape[-2:] == (size, size):
        return x.contiguous()
    x = F.interpolate(
        x.float(), size=(size, size), mode="bilinear", antialias=True, align_corners=False
    )
    return x.round_().clamp_(0, 255).to(torch.uint8)


def command_points(tokens: torch.Tensor, max_points: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixel points written in the commands, in order.

    tokens: ``(B, L)`` ids. Coordinate tokens pair up in order (x, y), (x, y), ...
    Returns ``points (B, P, 2)`` in normalised image units [-1, 1] (pixel centres) and
    ``valid (B, P)`` bool, with ``P = max_points``.
    """
    is_coord = (tokens >= COORD_OFFSET) & (tokens < COORD_OFFSET + NUM_COORDS)
    value = pixels_to_unit((tokens - COORD_OFFSET).clamp(0, COORD_MAX).float())
    rank = torch.cumsum(is_coord.long(), dim=1) - 1
    point = rank // 2
    B, P = tokens.shape[0], max_points
    out = torch.zeros(B, 2, P + 1, device=tokens.device)
    for axis in (0, 1):
        slot = torch.where(is_coord & (rank % 2 == axis) & (point < P), point, P)
        out[:, axis].scatter_(1, slot, torch.where(slot < P, value, 0.0))
    count = torch.clamp(is_coord.sum(1) // 2, max=P)
    valid = torch.arange(P, device=tokens.device)[None] < count[:, None]
    return out[:, :, :P].transpose(1, 2), valid


@torch.no_grad()
def coordinate_channels(
    tokens: torch.Tensor, size: int, max_points: int, sigma: float
) -> torch.Tensor:
    """``(B, 4, size, size)``: CoordConv x, y, then the command-point and point-order channels."""
    points, valid = command_points(tokens, max_points)
    used = int(valid.sum(1).max()) if valid.numel() else 0
    points, valid = points[:, :used], valid[:, :used]  # only as many points as the batch holds
    grid = (torch.arange(size, device=tokens.device, dtype=torch.float32) + 0.5) / size * 2.0 - 1.0
    B = tokens.shape[0]
    out = torch.zeros(B, 4, size, size, device=tokens.device)
    out[:, 0] = grid[None, None, :]
    out[:, 1] = grid[None, :, None]
    if used:
        gx = (
            torch.exp(-((grid - points[..., :1]) ** 2) / (2 * sigma**2)) * valid[..., None]
        )  # (B, P, S)
        gy = torch.exp(-((grid - points[..., 1:]) ** 2) / (2 * sigma**2))
        bumps = gy[..., :, None] * gx[..., None, :]  # (B, P, S, S)
        order = torch.arange(1, used + 1, device=tokens.device) / valid.sum(1, keepdim=True).clamp(
            min=1
        )
        out[:, 2] = bumps.amax(1)
        out[:, 3] = bumps.mul_(order.clamp_(max=1.0)[..., None, None]).amax(1)
    return out


class CoordinateTokens(nn.Module):
    """Base of the token embeddings: a coordinate token also gets Fourier features of its value
    and an x/y role embedding, so ``[144, 123]`` carries its numbers, not two arbitrary symbols.

    A base class rather than a submodule, so that its layers keep their checkpoint names
    (``coord_proj``, ``role``).
    """

    def init_coordinates(self, dim: int, fourier: int) -> None:
        """Create the layers (``freqs`` buffer, ``coord_proj``, ``role``) for width ``dim``."""
        self.register_buffer(
            "freqs", math.pi * 2.0 ** torch.linspace(0, 6, fourier), persistent=False
        )
        self.coord_proj = nn.Linear(2 * fourier, dim)
        self.role = nn.Embedding(2, dim)

    def coordinate_embedding(self, tokens: torch.Tensor) -> torch.Tensor:
        """``(B, L)`` ids -> ``(B, L, D)``: value features + role on coordinate tokens, else 0."""
        is_coord = (tokens >= COORD_OFFSET) & (tokens < COORD_OFFSET + NUM_COORDS)
        value = (tokens - COORD_OFFSET).clamp(0, COORD_MAX).float() / COORD_MAX
        angles = value[..., None] * self.freqs
        coord = self.coord_proj(torch.cat([angles.sin(), angles.cos()], -1))
        role = self.role(((torch.cumsum(is_coord.long(), 1) - 1) % 2).clamp(min=0))
        return (coord + role) * is_coord[..., None]


class CommandEncoder(CoordinateTokens):
    """``(B, L)`` ids -> token features ``(B, L, D)`` and pooled ``(B, D)``."""

    def __init__(self, cfg: ModelConfig, fourier: int = 16):
        super().__init__()
        d = cfg.text_dim
        self.embed = nn.Embedding(cfg.vocab_size, d, padding_idx=0)
        self.init_coordinates(d, fourier)
        self.pos = nn.Parameter(torch.randn(cfg.max_len, d) * 0.02)
        layer = nn.TransformerEncoderLayer(
            d, cfg.text_heads, 2 * d, 0.0, activation="gelu", batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, cfg.text_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)

    def forward(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.embed(tokens) + self.pos[: tokens.shape[1]] + self.coordinate_embedding(tokens)
        pad = tokens == 0
        x = self.norm(self.encoder(x, src_key_padding_mask=pad))
        keep = (~pad).float()[..., None]
        pooled = (x * keep).sum(1) / keep.sum(1).clamp(min=1.0)
        return x, pooled


class FiLMBlock(nn.Module):
    """Conv -> GroupNorm (no affine) -> ``(1 + gamma) * h + beta`` from the command -> ReLU."""

    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int, cond_dim: int):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, kernel, stride, kernel // 2, bias=False)
        self.norm = nn.GroupNorm(min(8, c_out), c_out, affine=False)
        self.film = nn.Linear(cond_dim, 2 * c_out)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.film(cond)[..., None, None].chunk(2, dim=1)
        return F.relu(torch.addcmul(beta, self.norm(self.conv(x)), 1.0 + gamma))


class FiLMTrunk(nn.Module):
    """Base of the networks that see the image through `FiLMBlock` s conditioned on their text.

    ``stem``: a stride-2 5x5 block over RGB and the 4 `coordinate_channels`; ``blocks``: one 3x3
    block per stride. A base class rather than a submodule, so that its layers keep their
    checkpoint names (``stem.*``, ``blocks.*``). The subclass's ``cfg`` has ``image_size``.
    """

    def init_trunk(self, channels: Sequence[int], strides: Sequence[int], cond_dim: int) -> None:
        """Create ``stem`` and ``blocks``: ``channels`` widths, conditioned on ``cond_dim``."""
        self.stem = FiLMBlock(3 + 4, channels[0], 5, 2, cond_dim)
        self.blocks = nn.ModuleList(
            FiLMBlock(a, b, 3, s, cond_dim) for a, b, s in zip(channels[:-1], channels[1:], strides)
        )

    def check_inputs(self, images: torch.Tensor, tokens: torch.Tensor, max_len: int, name: str):
        """Raise ValueError unless ``images`` are ``(B, 3, S, S)``, ``tokens (B, <= max_len)``."""
        size = self.cfg.image_size
        if images.ndim != 4 or images.shape[1:] != (3, size, size):
            raise ValueError(f"images must be (B, 3, {size}, {size}), got {tuple(images.shape)}")
        if tokens.ndim != 2 or tokens.shape[0] != images.shape[0] or tokens.shape[1] > max_len:
            raise ValueError(
                f"{name} must be (B, <= {max_len}) matching images, got {tuple(tokens.shape)}"
            )

    def trunk(
        self,
        images: torch.Tensor,
        tokens: torch.Tensor,
        cond: torch.Tensor,
        max_points: int,
        point_sigma: float,
    ) -> list[torch.Tensor]:
        """The feature map after each of ``blocks``, for images ``(B, 3, S, S)`` in [0, 1], the
        ``(B, L)`` tokens whose points are drawn (`coordinate_channels`) and ``cond (B, D)``."""
        coords = coordinate_channels(tokens, self.cfg.image_size, max_points, point_sigma)
        x = self.stem(torch.cat([images - 0.5, coords], dim=1), cond)
        maps = []
        for block in self.blocks:
            x = block(x, cond)
            maps.append(x)
        return maps

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def grasp_axis(yaw: torch.Tensor) -> torch.Tensor:
    """Tool yaws ``(B,)`` (rad) -> the axis the fingers close across, ``(B, 2)`` = (cos 2φ, sin
    2φ): a yaw and the yaw half a turn away grasp alike."""
    return torch.stack([torch.cos(2 * yaw), torch.sin(2 * yaw)], -1)


def grasp_turn(axis: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Grasp axes ``(B, 2)`` (their direction as `grasp_axis`; any length) and tool yaws ``(B,)``
    (rad) -> ``(B, 2)``: the turn Δ (rad, in [-π/2, π/2]) that lines the fingers up the nearer
    way, and cos 2Δ (1 lined up, -1 square across, where the two ways tie)."""
    twice = torch.atan2(axis[:, 1], axis[:, 0]) - 2 * yaw
    twice = torch.atan2(torch.sin(twice), torch.cos(twice))
    return torch.stack([twice / 2, torch.cos(twice)], -1)


def _read(own: torch.Tensor, given: torch.Tensor | None) -> torch.Tensor:
    """What the head reads: ``given`` where it is not NaN (training's forcing), else ``own``."""
    return own if given is None else torch.where(torch.isnan(given), own, given)


class SpatialSoftmax(nn.Module):
    """``(B, C, H, W)`` -> ``(B, K, 2)`` expected (x, y) in [-1, 1] of K learned 1x1 heat maps."""

    def __init__(self, channels: int, keypoints: int):
        super().__init__()
        self.proj = nn.Conv2d(channels, keypoints, 1)

    def attention(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, H, W)`` -> the K heat maps ``(B, K, H, W)``, each summing to 1."""
        B, _, H, W = x.shape
        return torch.softmax(self.proj(x).flatten(2), dim=-1).view(B, -1, H, W)

    @staticmethod
    def expected(attn: torch.Tensor) -> torch.Tensor:
        """Heat maps ``(B, K, H, W)`` -> their expected (x, y) ``(B, K, 2)`` in [-1, 1]."""
        _, _, H, W = attn.shape
        ys = (torch.arange(H, device=attn.device, dtype=attn.dtype) + 0.5) / H * 2 - 1
        xs = (torch.arange(W, device=attn.device, dtype=attn.dtype) + 0.5) / W * 2 - 1
        return torch.stack([(attn.sum(2) * xs).sum(-1), (attn.sum(3) * ys).sum(-1)], dim=-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.expected(self.attention(x))


class ActionHead(nn.Module):
    """Features ``(B, F)`` -> bin logits ``(B, 7, 256)``, each dimension conditioned on the bins of
    the dimensions decided before it in ``order`` (`ModelConfig.decision_order`).

    With ``bins (B, 7)`` (training: teacher forcing) every dimension sees the given earlier
    bins, in one pass; without, the greedy bins are picked one dimension at a time and the
    returned logits are those along that greedy path (`decode` also samples).
    """

    def __init__(self, features: int, hidden: int, dropout: float, order=tuple(range(ACTION_DIM))):
        super().__init__()
        self.trunk = nn.Sequential(
            nn.Linear(features, hidden), nn.ReLU(), nn.Dropout(dropout), nn.Linear(hidden, hidden)
        )
        self.previous = nn.Embedding(
            ACTION_DIM * NUM_BINS, hidden
        )  # (dimension, bin) -> context for later dims
        self.dimension = nn.Parameter(torch.zeros(ACTION_DIM, hidden))
        self.weight = nn.Parameter(torch.randn(ACTION_DIM, hidden, NUM_BINS) * hidden**-0.5)
        self.bias = nn.Parameter(torch.zeros(ACTION_DIM, NUM_BINS))
        self.register_buffer("offsets", torch.arange(ACTION_DIM) * NUM_BINS, persistent=False)
        self.register_buffer(
            "bin_index", torch.arange(NUM_BINS, dtype=torch.float32), persistent=False
        )
        self.decisions = tuple(int(d) for d in order)
        order = torch.tensor(self.decisions)
        self.register_buffer("order", order, persistent=False)
        self.register_buffer("rank", torch.argsort(order), persistent=False)

    def forward(self, feats: torch.Tensor, bins: torch.Tensor | None = None) -> torch.Tensor:
        if bins is None:
            return self.decode(feats)[0]
        h = self.trunk(feats)
        embedded = self.previous(bins + self.offsets)[:, self.order]  # (B, 7, H) in decision order
        context = (torch.cumsum(embedded, 1) - embedded)[
            :, self.rank
        ]  # sum over the earlier decisions only
        z = F.relu(h[:, None] + context + self.dimension)
        return torch.einsum("bdh,dhk->bdk", z, self.weight) + self.bias

    def decode(
        self,
        feats: torch.Tensor,
        temperature: float = 0.0,
        generator: torch.Generator | None = None,
        arm: str = "draw",
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Pick the bins one dimension at a time: ``(logits (B, 7, 256) along the picks,
        bins (B, 7))``.

        The gripper, and with ``arm="draw"`` every arm dimension, is drawn from
        ``softmax(logits / temperature)`` with ``generator`` (temperature 0: the arg-max). With
        ``arm="mean"`` each arm dimension takes the bin nearest the mean of its distribution
        (given the picks before it): the expected action, as a regression head would give.
        """
        if arm not in ARM_DECODINGS:
            raise ValueError(f"arm decoding must be one of {ARM_DECODINGS}, got {arm!r}")
        h = self.trunk(feats)
        context, logits, picks = torch.zeros_like(h), [None] * ACTION_DIM, [None] * ACTION_DIM
        for d in self.decisions:
            logits[d] = F.relu(h + context + self.dimension[d]) @ self.weight[d] + self.bias[d]
            if arm == "mean" and d != GRIPPER:
                probs = torch.softmax(logits[d].float(), -1)
                picks[d] = (probs @ self.bin_index).round_().long()
            elif temperature > 0:
                probs = torch.softmax(logits[d].float() / temperature, -1)
                picks[d] = torch.multinomial(probs, 1, generator=generator)[:, 0]
            else:
                picks[d] = logits[d].argmax(-1)
            context = context + self.previous(picks[d] + self.offsets[d])
        return torch.stack(logits, 1), torch.stack(picks, 1)


#: the "previous action" of an episode's first step: stand still, hand open
REST_ACTION = np.array([0, 0, 0, 0, 0, 0, 1], dtype=np.float32)


class SteerablePolicyNet(FiLMTrunk):
    """``(images (B,3,S,S) float in [0,1], tokens (B,L) int64[, states (B,7)][, last_actions (B,7)])
    -> logits (B, 7, 256)``.

    ``bins (B, 7)``: teacher-force the action head (training); without, the logits are those
    of the greedy action (`ActionHead`). ``return_points=True`` also returns the keypoints
    ``(B, 3, 2)`` in [-1, 1]. ``head_points (B, 3, 2)``: keypoints the head reads instead of its
    own, NaN where it reads its own (training's keypoint forcing); the returned ones are its own.
    ``head_axis (B, 2)`` likewise for the grasp axis; ``return_axis=True`` returns ``(logits,
    keypoints, grasp axis (B, 2) or None)`` (`features`).
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.text = CommandEncoder(cfg)
        d, ch = cfg.text_dim, cfg.channels
        self.init_trunk(ch, cfg.strides, d)
        self.register_buffer("state_mean", torch.zeros(ACTION_DIM))
        self.register_buffer("state_std", torch.ones(ACTION_DIM))
        self.register_buffer("action_mean", torch.zeros(ACTION_DIM))
        self.register_buffer("action_std", torch.ones(ACTION_DIM))
        self.register_buffer("camera_pos", torch.zeros(3))
        self.register_buffer("camera_mat", torch.eye(3))
        self.register_buffer("camera_focal", torch.ones(2))
        self.register_buffer("keypoint_heights", torch.tensor(KEYPOINT_HEIGHTS))
        if cfg.use_camera:
            self.set_camera(policy_camera())
        self.keypoints = SpatialSoftmax(ch[1], NUM_KEYPOINTS)
        grid = cfg.image_size // (2 * math.prod(cfg.strides))
        lifted = 3 * (NUM_KEYPOINTS - 1) * cfg.use_camera
        turn = 2 * cfg.use_grasp_axis  # `grasp_turn`'s two numbers
        geometry_in = 2 * NUM_KEYPOINTS + ACTION_DIM * cfg.use_state + lifted + turn
        self.geometry = nn.Sequential(
            nn.Linear(geometry_in, GEOMETRY_DIM),
            nn.ReLU(),
            nn.Linear(GEOMETRY_DIM, GEOMETRY_DIM),
            nn.ReLU(),
        )
        if cfg.use_grasp_axis:
            self.axis = nn.Sequential(
                nn.Linear(ch[1], AXIS_HIDDEN), nn.ReLU(), nn.Linear(AXIS_HIDDEN, 2)
            )
        head_in = (
            ch[-1] * grid * grid
            + 2 * NUM_KEYPOINTS
            + GEOMETRY_DIM
            + d
            + lifted
            + turn
            + ACTION_DIM * (cfg.use_state + cfg.use_last_action)
        )
        self.head = ActionHead(head_in, cfg.hidden, cfg.dropout, cfg.decision_order)

    def set_input_stats(self, states: np.ndarray, actions: np.ndarray) -> None:
        """Store the mean / std of ``(N, 7)`` training states and actions, which normalise the
        state and previous-action inputs."""
        for name, values in (("state", states), ("action", actions)):
            values = torch.as_tensor(np.asarray(values, dtype=np.float32))
            getattr(self, f"{name}_mean").copy_(values.mean(0))
            getattr(self, f"{name}_std").copy_(values.std(0).clamp(min=1e-3))

    def set_camera(self, camera) -> None:
        """Store the fixed camera (`steerlab.sim.Camera`: position, rotation, focal lengths in
        256-frame pixels) that `lift` uses; a new network holds the sim's `policy_camera`."""
        for name, value in (("pos", camera.pos), ("mat", camera.mat), ("focal", camera.focal)):
            getattr(self, f"camera_{name}").copy_(
                torch.as_tensor(np.asarray(value, dtype=np.float32))
            )

    def lift(self, points: torch.Tensor, tool: torch.Tensor) -> torch.Tensor:
        """Object and target keypoints ``(B, 3, 2)`` in [-1, 1] and tool positions ``(B, 3)`` (m) ->
        ``(B, 6)``: each keypoint's ray meets its `KEYPOINT_HEIGHTS` plane at P; returns
        ``(P - tool) / RELATIVE_SCALE`` for the object, then the target, clipped to +-5. The same
        ray as `steerlab.sim.Camera.unproject` with ``z=``, in torch, so it runs inside the
        network."""
        uv = unit_to_pixels(points[:, 1:]) + 0.5  # continuous 0..256 coordinates
        ray = torch.stack(
            [
                (uv[..., 0] - NUM_COORDS / 2) / self.camera_focal[0],
                (NUM_COORDS / 2 - uv[..., 1]) / self.camera_focal[1],
                -torch.ones_like(uv[..., 0]),
            ],
            -1,
        )
        ray = ray @ self.camera_mat.T  # (B, 2, 3) base-frame directions
        down = torch.clamp(
            ray[..., 2], max=-1e-3
        )  # rays at or above the horizon meet the plane far away
        t = (self.keypoint_heights - self.camera_pos[2]) / down
        where = self.camera_pos + ray * t[..., None]
        return ((where - tool[:, None]) / RELATIVE_SCALE).clamp(-5.0, 5.0).flatten(1)

    def forward(
        self,
        images: torch.Tensor,
        tokens: torch.Tensor,
        states: torch.Tensor | None = None,
        bins: torch.Tensor | None = None,
        return_points: bool = False,
        last_actions: torch.Tensor | None = None,
        head_points: torch.Tensor | None = None,
        head_axis: torch.Tensor | None = None,
        return_axis: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, ...]:
        feats, points, axis = self.features(
            images, tokens, states, last_actions, head_points, head_axis
        )
        logits = self.head(feats, bins)
        if return_axis:
            return logits, points, axis
        return (logits, points) if return_points else logits

    def sample(
        self,
        images: torch.Tensor,
        tokens: torch.Tensor,
        states: torch.Tensor | None = None,
        last_actions: torch.Tensor | None = None,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        arm: str = "draw",
        head_points: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Action bins ``(B, 7)`` decoded as `ActionHead.decode` (``temperature`` 0: greedy);
        inputs as `forward`; ``head_points`` as `features`."""
        feats = self.features(images, tokens, states, last_actions, head_points)[0]
        return self.head.decode(feats, temperature, generator, arm)[1]

    def features(
        self,
        images: torch.Tensor,
        tokens: torch.Tensor,
        states: torch.Tensor | None = None,
        last_actions: torch.Tensor | None = None,
        head_points: torch.Tensor | None = None,
        head_axis: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """The head's input ``(B, F)``, the network's own keypoints ``(B, 3, 2)`` and its grasp
        axis ``(B, 2)`` (None without ``use_grasp_axis``). ``head_axis (B, 2)``: an axis the
        head reads instead of its own, NaN where it reads its own (training's forcing)."""
        cfg = self.cfg
        self.check_inputs(images, tokens, cfg.max_len, "tokens")
        _, cond = self.text(tokens)
        maps = self.trunk(images, tokens, cond, cfg.max_points, cfg.point_sigma)
        attn = self.keypoints.attention(maps[0])
        x, points = maps[-1], self.keypoints.expected(attn)
        seen = _read(points, head_points)
        feats = [x.flatten(1), seen.flatten(1), cond]
        geometry = [seen.flatten(1)]
        if cfg.use_state:
            if states is None:
                raise ValueError("this policy was trained with use_state=True: pass states (B, 7)")
            feats.append((states - self.state_mean) / self.state_std)
            geometry.append(feats[-1])
        if cfg.use_camera:
            feats.append(self.lift(seen, states[:, :3]))
            geometry.append(feats[-1])
        axis = None
        if cfg.use_grasp_axis:
            glimpse = torch.einsum("bhw,bchw->bc", attn[:, OBJECT_KEYPOINT], maps[0])
            axis = self.axis(glimpse)
            read = _read(axis.detach(), head_axis)  # the axis learns from its own loss only
            feats.append(grasp_turn(read, states[:, 5]))
            geometry.append(feats[-1])
        feats.append(self.geometry(torch.cat(geometry, dim=1)))
        if cfg.use_last_action:
            if last_actions is None:
                raise ValueError(
                    "this policy was trained with use_last_action=True: pass last_actions (B, 7)"
                )
            feats.append((last_actions - self.action_mean) / self.action_std)
        return torch.cat(feats, dim=1), points, axis
