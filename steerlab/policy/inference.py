"""`Policy`: a trained network plus its tokenizers, acting on (camera image, command text).

Every command first goes through the steering-command grammar (``steerlab.commands.parse``
unless another ``parse`` callable is given), so unparseable text is rejected with the
grammar's own error before it reaches the model. The network gives a distribution over 256
bins per action dimension, one dimension after another; `Policy` turns it into an action:

* the **gripper** bin is *drawn* (``temperature`` `TEMPERATURE`; 0 takes the arg-max) from a
  seeded generator that `Policy.reset` can re-seed per episode;
* each **arm** dimension (``arm`` `ARM_DECODING`, "mean") takes the bin nearest the *mean* of its
  distribution given the picks before it, the expected motion; ``arm="draw"`` draws it too.

Why: the arg-max of a spread-out distribution is its tallest spike, and a policy that picks
"stand still" (or "keep the hand open") sees the same frame again and picks it again, for
ever; drawing every bin breaks those loops but adds a step's worth of noise to every motion,
which lands the last carry step beside a block instead of on it. The mean keeps the arm
moving and precise, the drawn gripper keeps the hand deciding. ``steerlab eval-policy --arm``
and ``--temperature`` compare the decodings on seeded episodes; `data_samples/README.md`
records how the shipped checkpoints fare under each.

A point command's pixel is one of the keypoints the network locates itself (the object the hand
goes to, the target the object goes to), and the head was trained to read given keypoints in
place of its own (`steerlab.policy.TrainConfig.keypoint_forcing`): with ``ground_points`` (the
default, `GROUND_POINTS`) `Policy` hands it that pixel, so "grasp the toothbrush at [10, 136]"
reaches an object the network has never seen. It trusts the pixel: a high level that guesses
pixels badly (the tiny learned reasoner) does better with ``ground_points=False``.

The one thing a policy remembers is its last action, which the network reads
(``use_last_action``): `Policy.act` feeds it back and `Policy.reset` starts an episode (with
the arm at rest, or with the action that brought it where it is). The batch methods take
``last_actions`` explicitly and remember nothing.

Taught in notebook 03_training_a_steerable_policy.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from steerlab.conventions import COORD_MAX, REST_ACTION, unit_to_pixels
from steerlab.policy.frames import command_keypoints
from steerlab.policy.model import ARM_DECODINGS, SteerablePolicyNet, prepare_images
from steerlab.policy.tokens import ActionTokenizer, CommandTokenizer, normalize_command

_CACHE_SIZE = 4096
TEMPERATURE = 1.0  # default sampling temperature of `Policy` (0: greedy)
ARM_DECODING = "mean"  # default arm decoding of `Policy`: "mean" or "draw" (`ActionHead.decode`)
GROUND_POINTS = True  # default of `Policy`'s ``ground_points`` (evaluate notes (r))


def _finite_rows(values, rows: int, what: str) -> np.ndarray:
    """``values`` as a ``(rows, 7)`` float32 array; ValueError naming ``what`` if it is not real,
    finite numbers of that shape (a ``(7,)`` vector counts as one row)."""
    a, want = np.asarray(values), f"{what} must be finite real numbers of shape ({rows}, 7)"
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{want}, got dtype {a.dtype}")
    if a.shape != (rows, 7) and not (rows == 1 and a.shape == (7,)):
        raise ValueError(f"{want}, got shape {a.shape}")
    a = a.astype(np.float32).reshape(rows, 7)
    if not np.isfinite(a).all():
        bad = sorted({int(j) for j in np.argwhere(~np.isfinite(a))[:, 1]})
        raise ValueError(f"{want}, got non-finite entries at indices {bad}: {a.tolist()}")
    return a


def _default_parse(text: str):
    from steerlab.commands import parse  # imported lazily: the grammar knows nothing of torch

    return parse(text)


class Policy:
    """Act with a `SteerablePolicyNet`.

    parse: callable raising on a bad command (default ``steerlab.commands.parse``).
    device: torch device for the network ("cpu", "cuda", ...).
    temperature: drawn bins come from ``softmax(logits / temperature)``; 0 takes the arg-max.
    arm: "mean" (each arm dimension takes its distribution's mean bin) or "draw" (drawn like the
        gripper).
    seed: seeds the draws (`reset` can re-seed).
    ground_points: the head reads a point command's pixel as the keypoint it names
        (`steerlab.policy.frames.command_keypoints`) instead of the network's own estimate, as
        training's keypoint forcing has it read the true keypoints.
    """

    def __init__(
        self,
        model: SteerablePolicyNet,
        command_tokenizer: CommandTokenizer,
        action_tokenizer: ActionTokenizer,
        parse: Callable[[str], object] | None = None,
        device: str | torch.device = "cpu",
        temperature: float = TEMPERATURE,
        seed: int = 0,
        arm: str = ARM_DECODING,
        ground_points: bool = GROUND_POINTS,
    ):
        if not temperature >= 0:
            raise ValueError(f"temperature must be >= 0, got {temperature!r}")
        if arm not in ARM_DECODINGS:
            raise ValueError(f"arm must be one of {ARM_DECODINGS}, got {arm!r}")
        self.temperature = float(temperature)
        self.arm = arm
        self.ground_points = bool(ground_points)
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed))
        self.model = model.to(self.device).eval()
        self.command_tokenizer = command_tokenizer
        self.action_tokenizer = action_tokenizer
        self.parse = parse or _default_parse
        self._encoded: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._last_action = REST_ACTION.copy()

    @property
    def image_size(self) -> int:
        return self.model.cfg.image_size

    @property
    def uses_state(self) -> bool:
        return self.model.cfg.use_state

    def encode_command(self, command: str) -> np.ndarray:
        """Parse (raising the grammar's error if it fails) and tokenise one command -> ``(L,)``."""
        return self._encode(command)[0]

    def _encode(self, command: str) -> tuple[np.ndarray, np.ndarray]:
        """``(L,)`` token ids and ``(3, 2)`` `command_keypoints` of one command, cached."""
        key = normalize_command(command)
        entry = self._encoded.get(key)
        if entry is None:
            entry = (self.command_tokenizer.encode(key), command_keypoints(self.parse(key)))
            if len(self._encoded) >= _CACHE_SIZE:
                self._encoded.clear()
            self._encoded[key] = entry
        return entry

    def logits_batch(
        self,
        images: np.ndarray,
        commands: Sequence[str],
        states: np.ndarray | None = None,
        last_actions: np.ndarray | None = None,
    ) -> torch.Tensor:
        """``(B, H, W, 3)`` uint8 images, B commands[, (B, 7) states][, (B, 7) previous actions,
        `REST_ACTION` if omitted] -> ``(B, 7, 256)`` logits."""
        return self._forward(images, commands, states, last_actions)[0]

    def keypoints(
        self, image: np.ndarray, command: str, state: np.ndarray | None = None
    ) -> np.ndarray:
        """Where the network puts the gripper, the object and the target
        (`steerlab.policy.frames.KEYPOINTS`) for one image and command: ``(3, 2)`` float pixel
        coordinates [x, y] on the 0..255 grid."""
        states = None if state is None else np.asarray(state, dtype=np.float32)[None]
        points = self._forward(np.asarray(image)[None], [command], states, self._last_action[None])[
            1
        ][0]
        return unit_to_pixels(points).clamp(0.0, COORD_MAX).cpu().numpy()

    def network_inputs(self, images, commands, states, last_actions) -> tuple[torch.Tensor, ...]:
        """Checked network inputs for a batch (arguments as `logits_batch`): images, tokens,
        states (or None), previous actions, and the keypoints the head reads from the commands
        (None without ``ground_points``); what `act_batch` hands the network's ``sample``."""
        if isinstance(commands, str):
            raise ValueError("commands must be a sequence of str, one per image; use act() for one")
        x = prepare_images(images, self.image_size).to(self.device).float().div_(255.0)
        if len(commands) != x.shape[0]:
            raise ValueError(f"{x.shape[0]} images but {len(commands)} commands")
        encoded = [self._encode(c) for c in commands]
        tokens = torch.as_tensor(np.stack([ids for ids, _ in encoded])).to(self.device)
        pointed = (
            torch.as_tensor(np.stack([points for _, points in encoded])).to(self.device)
            if self.ground_points
            else None
        )
        s = None
        if states is not None:
            states = _finite_rows(states, x.shape[0], "states")
            s = torch.as_tensor(states).to(self.device) if self.uses_state else None
        elif self.uses_state:
            raise ValueError("this policy takes the 7-D state: pass state / states")
        last = (
            np.tile(REST_ACTION, (x.shape[0], 1))
            if last_actions is None
            else _finite_rows(last_actions, x.shape[0], "last_actions")
        )
        return x, tokens, s, torch.as_tensor(last).to(self.device), pointed

    @torch.inference_mode()
    def _forward(self, images, commands, states, last_actions) -> tuple[torch.Tensor, torch.Tensor]:
        x, tokens, s, last, pointed = self.network_inputs(images, commands, states, last_actions)
        return self.model(x, tokens, s, return_points=True, last_actions=last, head_points=pointed)

    @torch.inference_mode()
    def act_batch(
        self,
        images: np.ndarray,
        commands: Sequence[str],
        states: np.ndarray | None = None,
        last_actions: np.ndarray | None = None,
    ) -> np.ndarray:
        """Actions ``(B, 7)`` float32 for a batch, decoded at the policy's temperature and arm
        decoding (``last_actions`` as in `logits_batch`)."""
        x, tokens, s, last, pointed = self.network_inputs(images, commands, states, last_actions)
        bins = self.model.sample(
            x, tokens, s, last, self.temperature, self.generator, self.arm, pointed
        )
        return self.action_tokenizer.decode(bins.cpu().numpy())

    def act(self, image: np.ndarray, command: str, state: np.ndarray | None = None) -> np.ndarray:
        """Action ``(7,)`` for one ``(H, W, 3)`` uint8 image and one command (as `act_batch`);
        remembered as the next step's previous action."""
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or min(image.shape[:2]) < 1:
            raise ValueError(f"act: image must be (H, W, 3) uint8, got shape {image.shape}")
        if image.dtype != np.uint8:
            raise ValueError(f"act: image must be (H, W, 3) uint8, got dtype {image.dtype}")
        states = None if state is None else _finite_rows(state, 1, "act: state")
        action = self.act_batch(image[None], [command], states, self._last_action[None])[0]
        self._last_action = action.astype(np.float32)
        return action

    def probabilities(
        self, image: np.ndarray, command: str, state: np.ndarray | None = None
    ) -> np.ndarray:
        """Per-dimension bin probabilities ``(7, 256)`` for one image and command (after the
        remembered action), each dimension after the greedy picks of those decided before it."""
        states = None if state is None else np.asarray(state, dtype=np.float32)[None]
        logits = self.logits_batch(
            np.asarray(image)[None], [command], states, self._last_action[None]
        )[0]
        return torch.softmax(logits.float(), -1).cpu().numpy()

    def reset(self, last_action: np.ndarray | None = None, seed: int | None = None) -> None:
        """Start an episode: forget the last action (`REST_ACTION`), or take ``last_action`` (7,) as
        the one that brought the arm where it is (e.g. when taking over from the expert); ``seed``
        re-seeds the draws (so an episode's actions do not depend on the episodes before it)."""
        last = (
            REST_ACTION
            if last_action is None
            else _finite_rows(np.ravel(last_action), 1, "reset: last_action")[0]
        )
        self._last_action = last.astype(np.float32).copy()
        if seed is not None:
            self.generator.manual_seed(int(seed))
