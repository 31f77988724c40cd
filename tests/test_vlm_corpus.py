"""The web corpus: seeded, every kind (the held-out ones too), true points in the pixel grammar,
and no web-only kind in any robot task."""

import numpy as np
import pytest
import torch

from steerlab.commands import parse
from steerlab.commands.grammar import Point
from steerlab.conventions import to_pixels
from steerlab.sim import SPLIT_FAMILIES, sample_task
from steerlab.sim.camera import Camera
from steerlab.sim.catalog import HELD_OUT_NAMES, TRAIN_OBJECT_NAMES, WEB_NAMES, get_spec
from steerlab.vlm import (
    EVAL_SEED,
    KINDS,
    QUESTION_KINDS,
    SceneRenderer,
    build_corpus,
    cached_corpus,
    read_corpus,
    save_corpus,
    scene_questions,
    scene_seeds,
)
from steerlab.vlm.corpus import CORPUS_VERSION
from steerlab.vlm.scenes import sample_placements


@pytest.fixture(scope="module")
def renderer():
    r = SceneRenderer()
    yield r
    r.close()


def test_the_catalogue_has_forty_kinds_with_their_words():
    assert len(KINDS) >= 40
    assert set(HELD_OUT_NAMES) | set(TRAIN_OBJECT_NAMES) | set(WEB_NAMES) <= set(KINDS)
    assert len(WEB_NAMES) >= 24 and not set(WEB_NAMES) & set(HELD_OUT_NAMES)
    for words in KINDS.values():
        assert words.name and words.plural and words.colour and words.shape and words.category


def test_held_out_kinds_appear_in_the_corpus_scenes():
    kinds = {p.kind for s in range(200) for p in sample_placements(np.random.default_rng(s))}
    assert set(HELD_OUT_NAMES) <= kinds and len(kinds) >= 40


def test_same_seed_same_scene_and_questions(renderer):
    a, b = renderer.render(7), renderer.render(7)
    assert np.array_equal(a.image, b.image) and a.objects == b.objects
    assert not np.array_equal(a.image, renderer.render(8).image)
    qa = scene_questions(a, np.random.default_rng(3))
    assert qa == scene_questions(b, np.random.default_rng(3))
    assert {q.kind for q in qa} == set(QUESTION_KINDS) and qa[0].kind == "point"


def test_every_point_answer_is_the_projected_centre_and_parses(renderer):
    asked = 0
    for seed in range(6):
        scene = renderer.render(seed)
        camera = Camera.from_model(renderer.model)  # the scene's (jittered) camera
        for qa in scene_questions(scene, np.random.default_rng(seed)):
            if qa.kind != "point":
                continue
            (obj,) = [o for o in scene.visible() if o.kind == qa.subject]
            body = renderer.data.xpos[renderer.model.body(obj.name).id]
            assert qa.point == tuple(int(v) for v in to_pixels(camera.project(body))[0])
            command = parse(f"reach for the {obj.label} at {qa.answer}")
            assert isinstance(command, Point) and command.point == qa.point
            asked += 1
    assert asked >= 10


def test_robot_tasks_never_sample_a_web_only_kind_and_demos_no_held_out_one():
    for split, families in SPLIT_FAMILIES.items():
        for family in families:
            for seed in range(15):
                task, _ = sample_task(family, np.random.default_rng(seed), split)
                names = {*task.objects, task.target, task.second_target}
                assert not names & set(WEB_NAMES), (split, family, names)
                if split == "in_distribution":  # where demonstrations are collected
                    assert not names & set(HELD_OUT_NAMES), (family, names)
    for name in WEB_NAMES:
        with pytest.raises(ValueError, match="unknown object"):
            get_spec(name)


def test_evaluation_seeds_are_disjoint_from_training_seeds():
    assert not set(scene_seeds("train", 1000)) & set(scene_seeds("eval", 1000))
    assert scene_seeds("eval", 2) == [EVAL_SEED, EVAL_SEED + 1]
    with pytest.raises(ValueError, match="at most"):
        scene_seeds("train", EVAL_SEED + 1)


def test_corpus_is_seeded_and_cached(tmp_path):
    corpus = build_corpus([3, 4], image_size=32)
    assert corpus.images.shape == (2, 3, 32, 32) and corpus.images.dtype == torch.uint8
    assert len(corpus) == len(corpus.answers) == len(corpus.qa_scene) > 4
    again = read_corpus(save_corpus(tmp_path / "c.npz", build_corpus([3, 4], image_size=32)))
    assert torch.equal(corpus.images, again.images) and corpus.answers == again.answers
    points = corpus.points[np.array(corpus.kinds) == "point"]
    assert len(points) and (points >= 0).all()
    cached = cached_corpus(tmp_path, "eval", 2, 32)
    assert (tmp_path / f"eval-2-32px-v{CORPUS_VERSION}.npz").is_file()
    assert cached.questions == cached_corpus(tmp_path, "eval", 2, 32).questions
