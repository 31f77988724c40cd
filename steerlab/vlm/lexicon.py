"""The web corpus's words for every object kind: name, synonyms, plural, colour, shape, category.

`KINDS` covers the whole catalogue: the robot's training objects and targets, the four held-out
kinds and the web-only kinds (`steerlab.sim.catalog.WEB_OBJECTS`). A kind's ``name`` is its
catalogue label ("green block"), the text a robot task uses; the other words are what a web
caption might call it. `group_of` sorts kinds into the groups evaluation reports apart.
"""

from __future__ import annotations

from dataclasses import dataclass

from steerlab.sim.catalog import (
    HELD_OUT_OBJECTS,
    TARGETS,
    TRAIN_OBJECTS,
    WEB_OBJECTS,
    ObjectSpec,
)

COLOUR_WORDS = (
    "red",
    "orange",
    "yellow",
    "green",
    "blue",
    "purple",
    "pink",
    "brown",
    "white",
    "gray",
    "black",
)
SHAPE_WORDS = ("round", "long", "square", "flat", "curved", "hollow", "tall", "ring-shaped")
#: the catalogue's categories and their plural in questions ("how many tools are there?")
CATEGORY_PLURALS = {"food": "food items", "toy": "toys", "tool": "tools", "container": "containers"}
#: evaluation groups: robot training objects (and targets), held-out kinds, web-only kinds
GROUPS = ("train", "held_out", "web")


@dataclass(frozen=True)
class KindWords:
    """The words of one kind. name: the catalogue label; synonyms: other names; plural: of the
    name; colour: one of `COLOUR_WORDS`; shape: one of `SHAPE_WORDS`; category: the catalogue's."""

    name: str
    synonyms: tuple[str, ...]
    plural: str
    colour: str
    shape: str
    category: str

    def __post_init__(self):
        if self.colour not in COLOUR_WORDS or self.shape not in SHAPE_WORDS:
            raise ValueError(f"KindWords {self.name!r}: colour or shape word not in the lists")
        if self.category not in CATEGORY_PLURALS:
            raise ValueError(f"KindWords {self.name!r}: unknown category {self.category!r}")


#: kind -> (synonyms, plural, colour, shape); the category is the catalogue's
_WORDS = {
    "carrot": ((), "carrots", "orange", "long"),
    "spoon": (("teaspoon",), "spoons", "gray", "long"),
    "mushroom": (("toadstool",), "mushrooms", "brown", "round"),
    "eggplant": (("aubergine",), "eggplants", "purple", "long"),
    "corn": (("corncob",), "corncobs", "yellow", "long"),
    "banana": ((), "bananas", "yellow", "curved"),
    "green_block": (("green cube",), "green blocks", "green", "square"),
    "yellow_block": (("yellow cube",), "yellow blocks", "yellow", "square"),
    "plate": (("dish",), "plates", "white", "flat"),
    "bowl": ((), "bowls", "blue", "hollow"),
    "pot": (("saucepan",), "pots", "gray", "hollow"),
    "towel": (("cloth", "napkin"), "towels", "blue", "flat"),
    "watermelon": (("melon",), "watermelons", "green", "round"),
    "toothbrush": (("brush",), "toothbrushes", "white", "long"),
    "screw": (("bolt",), "screws", "gray", "long"),
    "hammer": (("mallet",), "hammers", "brown", "long"),
    "apple": ((), "apples", "red", "round"),
    "orange": (("tangerine",), "oranges", "orange", "round"),
    "lemon": (("lime",), "lemons", "yellow", "round"),
    "cucumber": (("gherkin",), "cucumbers", "green", "long"),
    "bread": (("loaf", "baguette"), "breads", "brown", "long"),
    "cookie": (("biscuit",), "cookies", "brown", "flat"),
    "cupcake": (("muffin",), "cupcakes", "pink", "round"),
    "egg": ((), "eggs", "white", "round"),
    "pepper": (("chili",), "peppers", "red", "curved"),
    "donut": (("doughnut",), "donuts", "brown", "ring-shaped"),
    "duck": (("rubber duck", "toy duck"), "ducks", "yellow", "round"),
    "car": (("toy car",), "cars", "blue", "square"),
    "ball": (("tennis ball",), "balls", "green", "round"),
    "die": (("dice",), "dice", "white", "square"),
    "marker": (("pen",), "markers", "pink", "long"),
    "knife": ((), "knives", "black", "long"),
    "screwdriver": ((), "screwdrivers", "red", "long"),
    "wrench": (("spanner",), "wrenches", "gray", "long"),
    "key": ((), "keys", "yellow", "long"),
    "tape": (("tape roll",), "tapes", "gray", "ring-shaped"),
    "battery": ((), "batteries", "black", "long"),
    "mug": (("cup", "coffee mug"), "mugs", "red", "hollow"),
    "can": (("soda can", "tin"), "cans", "red", "tall"),
    "bottle": ((), "bottles", "green", "tall"),
    "jar": ((), "jars", "blue", "tall"),
    "box": (("carton", "cardboard box"), "boxes", "brown", "square"),
    "tray": ((), "trays", "black", "flat"),
    "basket": ((), "baskets", "brown", "hollow"),
    "book": ((), "books", "green", "flat"),
    "board": (("cutting board",), "boards", "brown", "flat"),
    "phone": (("cell phone", "smartphone"), "phones", "black", "flat"),
}

SPECS: dict[str, ObjectSpec] = {
    s.name: s for s in TRAIN_OBJECTS + TARGETS + HELD_OUT_OBJECTS + WEB_OBJECTS
}
KINDS: dict[str, KindWords] = {
    kind: KindWords(SPECS[kind].label, syn, plural, colour, shape, SPECS[kind].category)
    for kind, (syn, plural, colour, shape) in _WORDS.items()
}
if set(KINDS) != set(SPECS):
    raise RuntimeError(f"lexicon and catalogue disagree: {sorted(set(KINDS) ^ set(SPECS))}")
_GROUP = {
    **{s.name: "train" for s in TRAIN_OBJECTS + TARGETS},
    **{s.name: "held_out" for s in HELD_OUT_OBJECTS},
    **{s.name: "web" for s in WEB_OBJECTS},
}


def group_of(kind: str) -> str:
    """The evaluation group of a kind: "train" (in robot data), "held_out" or "web"."""
    return _GROUP[kind]
