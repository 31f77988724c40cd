"""A tiny reasoner trained on the synthetic reaching dataset, shared by the reasoner tests."""

from steerlab.policy import synthetic_dataset
from steerlab.reasoner import ReasonerConfig, train_reasoner

TINY_NET = {
    "dim": 32,
    "heads": 2,
    "task_layers": 1,
    "layers": 1,
    "channels": [8, 16],
    "strides": [2],
}


def tiny_config(folder, out, **kw) -> ReasonerConfig:
    fields = dict(
        data=str(folder),
        out=str(out),
        steps=30,
        batch_size=16,
        image_size=32,
        lr=3e-3,
        warmup_steps=5,
        val_every=15,
        log_every=5,
        net=TINY_NET,
        progress=False,
        num_threads=1,
    )
    fields.update(kw)
    return ReasonerConfig(**fields)


def make_folder(tmp_path_factory):
    return synthetic_dataset(
        tmp_path_factory.mktemp("reasoner_data"), num_episodes=10, steps=8, image_size=32
    )


def train_tiny(folder, out, **kw):
    return train_reasoner(tiny_config(folder, out, **kw))
