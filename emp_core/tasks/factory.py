"""Which adapter serves a segment: the adaptation method by name.

``"emp"``: the elastic policy (:class:`~emp_core.adapt.elastic.ElasticMotionPolicy`, which
also needs the demonstration and its labels), ``"baseline"``: the rigid object-centric
policy (:class:`~emp_core.adapt.baseline.RigidObjectCentricPolicy`), ``"nominal"``: the
nominal policy unchanged (:class:`~emp_core.adapt.nominal.NominalAdapter`). Task files
(:meth:`emp_core.tasks.taskfile.TaskSegment.make_adapter`) build their adapters here.
"""

from __future__ import annotations

from typing import Any

import numpy.typing as npt

from emp_core.adapt.baseline import RigidObjectCentricPolicy
from emp_core.adapt.elastic import ElasticMotionPolicy
from emp_core.adapt.nominal import NominalAdapter
from emp_core.data.demonstration import Demonstration
from emp_core.ds.policy import Se3Policy
from emp_core.exceptions import InvalidInputError

from .task import Task

__all__ = ["ADAPTATION_METHODS", "make_adapter"]

#: The adaptation methods :func:`make_adapter` knows.
ADAPTATION_METHODS = ("emp", "baseline", "nominal")


def make_adapter(
    policy: Se3Policy,
    demo: Demonstration,
    task: Task,
    *,
    labels: npt.ArrayLike | None = None,
    method: str = "emp",
    **options: Any,
) -> ElasticMotionPolicy | RigidObjectCentricPolicy | NominalAdapter:
    """The adapter of ``method`` for one segment (policy, its demonstration, labels, task).

    ``options`` go to the adapter's constructor (see its class); InvalidInputError for an
    unknown method.
    """
    if method == "emp":
        return ElasticMotionPolicy(policy, demo, task, labels=labels, **options)
    if method == "baseline":
        return RigidObjectCentricPolicy(policy, task, **options)
    if method == "nominal":
        return NominalAdapter(policy)
    raise InvalidInputError(f"Unknown adaptation method {method!r} (emp | baseline | nominal)")
