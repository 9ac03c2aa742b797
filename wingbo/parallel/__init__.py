"""Ray, imported only here (and only when used): ``ray`` (connect, ``RayEvaluator`` for q-batches)
and ``pool`` (one bounded task pool for the jobs' Ray backends)."""

from wingbo.parallel.pool import TaskError, cluster_cpus, run_bounded
from wingbo.parallel.ray import RayEvaluationError, RayEvaluator, import_ray, init_ray

__all__ = ["RayEvaluator", "RayEvaluationError", "import_ray", "init_ray", "run_bounded", "cluster_cpus",
           "TaskError"]
