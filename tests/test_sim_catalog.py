"""Object catalogue: sizes, names and the unknown-name error."""

import pytest

from steerlab.sim.catalog import HELD_OUT_OBJECTS, TARGETS, TRAIN_OBJECTS, get_spec
from steerlab.sim.kinematics import GAP_RANGE


def test_catalogue_sizes_and_roles():
    assert len(TRAIN_OBJECTS) >= 8 and len(TARGETS) >= 4 and len(HELD_OUT_OBJECTS) >= 4
    assert all(s.role == "target" for s in TARGETS)
    assert all(s.held_out for s in HELD_OUT_OBJECTS) and not any(s.held_out for s in TRAIN_OBJECTS)
    names = [s.name for s in TRAIN_OBJECTS + TARGETS + HELD_OUT_OBJECTS]
    assert len(set(names)) == len(names)
    assert len({s.rgba for s in TRAIN_OBJECTS}) == len(TRAIN_OBJECTS)


@pytest.mark.parametrize("spec", TRAIN_OBJECTS + HELD_OUT_OBJECTS, ids=lambda s: s.name)
def test_graspable_objects_fit_the_gripper(spec):
    hx, hy, hz = spec.half_extents
    width = 2 * hy  # the grip closes across local y
    assert GAP_RANGE[0] + 0.002 < width <= 0.075, f"{spec.name} is {width * 1000:.0f} mm across the grip"
    assert 0.02 <= spec.mass <= 0.07


def test_unknown_name_lists_valid_ones():
    with pytest.raises(ValueError, match="rubber_duck.*carrot.*plate"):
        get_spec("rubber_duck")
    assert get_spec("green_block").label == "green block"
