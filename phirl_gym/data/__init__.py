"""Demonstration data: robomimic HDF5 datasets and progress annotations.

:mod:`phirl_gym.data.robomimic` reads and writes robomimic's layout, :mod:`phirl_gym.data.annotations`
holds progress annotations (the project JSON format and the paper authors' per-demo folders),
:mod:`phirl_gym.data.annotators` simulates biased human annotators and :mod:`phirl_gym.data.inspect`
summarises either kind of file.
"""

from phirl_gym.data._atomic import atomic_path, write_atomic
from phirl_gym.data.annotations import (
    AnnotationSet,
    DemoAnnotation,
    Segment,
    load_annotations,
    save_annotations,
    to_annotated_demos,
)
from phirl_gym.data.robomimic import DemoRecord, RobomimicDataset, read_robomimic, write_robomimic

__all__ = [
    "AnnotationSet",
    "DemoAnnotation",
    "DemoRecord",
    "RobomimicDataset",
    "Segment",
    "atomic_path",
    "load_annotations",
    "read_robomimic",
    "save_annotations",
    "to_annotated_demos",
    "write_atomic",
    "write_robomimic",
]
