"""Object catalogue: sizes, names and the unknown-name error."""

import pytest

from steerlab.sim.catalog import (
    COLOURS,
    HELD_OUT_OBJECTS,
    TARGETS,
    TRAIN_OBJECT_NAMES,
    TRAIN_OBJECTS,
    colour_of,
    get_spec,
    recolour,
    variant_base,
)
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
    assert GAP_RANGE[0] + 0.002 < width <= 0.075, (
        f"{spec.name} is {width * 1000:.0f} mm across the grip"
    )
    assert 0.02 <= spec.mass <= 0.07


def test_unknown_name_lists_valid_ones():
    with pytest.raises(ValueError, match="rubber_duck.*carrot.*plate"):
        get_spec("rubber_duck")
    assert get_spec("green_block").label == "green block"


def test_colour_variants_keep_the_shape_and_change_the_paint():
    base, green = get_spec("spoon"), get_spec("green_spoon")
    assert green.name == "green_spoon" and green.label == "green spoon"
    assert green.rgba == COLOURS["green"] != base.rgba
    assert (green.shape, green.sizes, green.mass, green.category) == (
        base.shape,
        base.sizes,
        base.mass,
        base.category,
    )
    assert green.half_extents == base.half_extents
    carrot = get_spec("yellow_carrot")  # the leaves turn a darker yellow
    assert carrot.accent is not None and carrot.accent[:3] == tuple(
        0.6 * c for c in COLOURS["yellow"][:3]
    )
    assert (
        recolour(base, "yellow").name == "spoon"
        and recolour(base, "yellow").rgba == COLOURS["yellow"]
    )
    assert (
        colour_of("green_block") == "green"
        and colour_of("spoon") is None
        and colour_of("green") is None
    )
    assert (
        variant_base("green_spoon") == "spoon"
        and variant_base("green_block") is None
        and variant_base("spoon") is None
    )


@pytest.mark.parametrize(
    "name", ["green_plate", "yellow_green_block", "purple_spoon", "green_rubber_duck"]
)
def test_bad_colour_variants_raise(name):
    with pytest.raises(ValueError, match="unknown object"):
        get_spec(name)


def test_colour_words_are_already_training_words():
    words = {w for n in TRAIN_OBJECT_NAMES for w in n.split("_")}
    assert set(COLOURS) <= words
    with pytest.raises(ValueError, match="colour"):
        recolour(get_spec("spoon"), "red")
