import ast
import importlib
import inspect
import io
import tokenize
from pathlib import Path

import numpy as np
import pytest
import torch

from steerlab import conventions as C

PACKAGE = Path(C.__file__).parent
GRID = np.arange(C.FRAME)  # every pixel coordinate 0..255
SIZES = (1, 16, 32, 49, 64, 98, 100, 128, 200, 256, 333, 480, 512, 640)

#: modules whose literal 255 / 256 mean something else than the pixel frame: path -> (count, what)
OTHER_MEANINGS = {
    "policy/tokens.py": (1, "NUM_BINS, the action-bin count"),
    "policy/model.py": (1, "the uint8 intensity range"),
    "policy/frames.py": (2, "uint8 intensities to [0, 1]"),
    "policy/inference.py": (1, "uint8 intensities to [0, 1]"),
    "policy/training.py": (1, "a validation batch of 256 frames"),
    "reasoner/data.py": (1, "uint8 intensities to [0, 1]"),
    "reasoner/decode.py": (1, "uint8 intensities to [0, 1]"),
    "reasoner/show.py": (1, "a display size"),
    "sim/env.py": (1, "the uint8 bound of the image observation"),
    "control/console_logic.py": (1, "the red of the click marks"),
    "viz/mujoco_geoms.py": (1, "8-bit colour channels"),
    "commands/lerobot_export.py": (1, "uint8 intensities to [0, 1]"),
    "bench/policy.py": (3, "256 random actions, uint8 intensities, bin ids"),
    "vlm/answerer.py": (1, "uint8 intensities to [0, 1]"),
    "vlm/training.py": (1, "uint8 intensities to [0, 1]"),
    "vlm/corpus.py": (2, "renders resized 256 at a time"),
}
#: frame literals still written out in modules that were being changed elsewhere (issue 17):
#: shrink this as they move onto steerlab.conventions
NOT_YET_MOVED: dict[str, int] = {}


def test_conventions_import_nothing_of_steerlab():
    tree = ast.parse(Path(C.__file__).read_text())
    imported = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in imported if m and m.split(".")[0] == "steerlab"]


def test_frame_constants():
    assert (C.FRAME, C.COORD_MAX) == (256, 255)


def test_pixels_and_unit_coordinates_round_trip():
    unit = C.pixels_to_unit(GRID.astype(np.float64))
    assert unit[0] == -1 + 1 / C.FRAME and unit[-1] == 1 - 1 / C.FRAME
    np.testing.assert_array_equal(C.unit_to_pixels(unit), GRID)
    t = torch.arange(C.FRAME, dtype=torch.float32)
    assert torch.equal(C.unit_to_pixels(C.pixels_to_unit(t)), t)


def test_frame_coordinates_floor_to_pixels():
    uv = np.stack([GRID + 0.5, GRID[::-1] + 0.999], -1)
    np.testing.assert_array_equal(C.to_pixels(uv), np.stack([GRID, GRID[::-1]], -1))
    assert C.to_pixels(uv).dtype == np.int16
    assert C.to_pixels([[300.0, -5.0], [np.nan, 3.0], [256.0, 0.0]]).tolist() == [
        [255, 0],
        [-1, -1],
        [255, 0],
    ]


@pytest.mark.parametrize("size", SIZES)
def test_image_and_frame_coordinates_round_trip(size):
    centres = C.frame_to_image(GRID + 0.5, size)  # each pixel's centre in the image
    np.testing.assert_array_equal(C.image_to_pixels(centres, size), GRID)
    assert C.image_to_pixels(0, size) == 0 and C.image_to_pixels(size - 1e-9, size) == C.COORD_MAX
    assert C.image_to_pixels(-3.0, size) == 0 and C.image_to_pixels(size + 3.0, size) == C.COORD_MAX
    image_pixels = np.arange(size)
    back = C.frame_to_image(C.image_to_pixels(image_pixels + 0.5, size) + 0.5, size)
    assert np.abs(back - (image_pixels + 0.5)).max() <= max(0.5, size / (2 * C.FRAME))
    whole = C.image_box_to_pixels((0, 0, size - 1, size - 1), size, size)
    assert whole == (0, 0, C.COORD_MAX, C.COORD_MAX)


def test_image_box_to_pixels_covers_the_frame_pixels_of_the_box():
    assert C.image_box_to_pixels((3, 5, 3, 6), 128, 128) == (6, 10, 7, 13)
    assert C.image_box_to_pixels((0, 0, 1, 1), 512, 512) == (0, 0, 0, 0)


def test_action_and_state_layouts():
    assert C.ACTION_NAMES[-1] == C.STATE_NAMES[-1] == "gripper"
    assert C.ACTION_DIM == C.STATE_DIM == 7
    assert C.ACTION_LOW.shape == C.ACTION_HIGH.shape == C.REST_ACTION.shape == (7,)
    np.testing.assert_array_equal(C.ACTION_HIGH[:6], -C.ACTION_LOW[:6])
    assert C.ACTION_HIGH[:3].tolist() == [0.05] * 3 and C.ACTION_HIGH[3:6].tolist() == [0.25] * 3
    assert (C.GRIPPER_CLOSED, C.GRIPPER_OPEN) == (C.ACTION_LOW[6], C.ACTION_HIGH[6]) == (0, 1)
    assert C.REST_ACTION.dtype == np.float32 and C.REST_ACTION.tolist() == [0] * 6 + [1]


def test_axes_are_signed_unit_vectors_of_the_base_frame():
    vectors = np.array(list(C.AXES.values()))
    np.testing.assert_array_equal(np.abs(vectors).sum(1), 1)
    np.testing.assert_array_equal(np.abs(vectors.sum(0)), 0)  # each axis both ways


@pytest.mark.parametrize(
    "module, name",
    [
        ("steerlab.sim", "to_pixels"),
        ("steerlab.sim.camera", "to_pixels"),
        ("steerlab.commands", "AXES"),
        ("steerlab.commands.grammar", "AXES"),
        ("steerlab.policy", "pixels_to_unit"),
        ("steerlab.policy", "unit_to_pixels"),
        ("steerlab.policy", "REST_ACTION"),
    ],
)
def test_public_names_are_the_conventions_themselves(module, name):
    assert getattr(importlib.import_module(module), name) is getattr(C, name)


def frame_literals(path: Path) -> list[str]:
    """``line: text`` of each literal 255 or 256 (int or float) in a module's code."""
    out = []
    for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
        if tok.type == tokenize.NUMBER and ast.literal_eval(tok.string) in (255, 256):
            out.append(f"{tok.start[0]}: {tok.line.strip()}")
    return out


def test_the_frame_size_is_written_only_in_conventions():
    """255 / 256 as the pixel frame belong in steerlab.conventions (FRAME, COORD_MAX)."""
    bad = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        name = path.relative_to(PACKAGE).as_posix()
        if name == "conventions.py":
            continue
        found = frame_literals(path)
        allowed = OTHER_MEANINGS.get(name, (0, ""))[0] + NOT_YET_MOVED.get(name, 0)
        if len(found) > allowed:
            bad[name] = found
    assert not bad, f"use steerlab.conventions.FRAME / COORD_MAX (or name the number): {bad}"


def test_seed_ranges_are_disjoint_and_the_suites_start_in_theirs():
    from steerlab.affordance.experiment import ONLINE_SEED
    from steerlab.affordance.rollouts import STATE_SEED
    from steerlab.control.experiment import oracle_experiment
    from steerlab.control.suites import make_suite
    from steerlab.incontext.experiment import incontext_experiment
    from steerlab.incontext.rubrics import make_rubric_suite
    from steerlab.reasoner.experiment import reasoner_experiment

    ranges = sorted(C.SEEDS.values(), key=lambda r: r.start)
    assert all(r.step == 1 and len(r) > 0 for r in ranges)
    assert all(a.stop <= b.start for a, b in zip(ranges, ranges[1:]))  # no seed in two ranges
    assert ranges[0].start == 0 and C.SEEDS["training"] == ranges[0]
    assert set(C.SEED_PURPOSES) <= set(C.SEEDS)
    assert {f"rubric_{p}" for p in C.SEED_PURPOSES} <= set(C.SEEDS)
    default = lambda f: inspect.signature(f).parameters["seed"].default  # noqa: E731
    assert default(make_suite) == C.SEEDS["dev"].start
    assert default(oracle_experiment) == C.SEEDS["report"].start
    assert default(reasoner_experiment) == C.SEEDS["report"].start
    assert default(incontext_experiment) == C.SEEDS["rubric_report"].start
    assert default(make_rubric_suite) == C.SEEDS["rubric_dev"].start
    assert STATE_SEED == C.SEEDS["affordance"].start
    assert ONLINE_SEED == C.SEEDS["affordance_online"].start


def test_evaluation_commands_start_on_the_report_range_unless_told():
    from steerlab.cli import build_parser, start_seed

    assert start_seed() == C.SEEDS["report"].start
    assert start_seed(seeds="dev") == C.SEEDS["dev"].start
    assert start_seed(seeds="dev", rubric=True) == C.SEEDS["rubric_dev"].start
    assert start_seed(123, "dev") == 123
    with pytest.raises(ValueError, match="dev, report"):
        start_seed(seeds="tuning")
    parser = build_parser()
    for argv in (["eval", "--suite", "oracle"], ["eval-policy", "--policy", "p.pt"]):
        args = parser.parse_args([*argv, "--seeds", "dev"])
        assert (args.seed, args.seeds) == (None, "dev")
        with pytest.raises(SystemExit):  # one or the other
            parser.parse_args([*argv, "--seeds", "dev", "--seed", "5"])
