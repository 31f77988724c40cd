"""Speed measurements behind ``steerlab bench`` and ``benchmarks/``: ours beside the raw MuJoCo or
torch ceiling, measured side by side in one run."""

from steerlab.bench.env import bench_env
from steerlab.bench.policy import bench_infer, bench_train
