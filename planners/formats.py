"""Every file format by name, in one place to import from: the reference CCBS XML files
(:mod:`planners.io.reference_xml`), MovingAI benchmarks (:mod:`planners.io.movingai`) and
our 3D YAML scenarios (:mod:`planners.io.yaml_scenario`). Each problem with a file raises
:class:`FormatError` (a ``ValueError``) naming the file, the line or field, and what was
expected."""

from __future__ import annotations

from planners.io.common import AgentTask, FormatError, check_task
from planners.io.movingai import (
    ScenEntry,
    load_movingai_map,
    load_scen,
    load_scen_entries,
    save_movingai_map,
)
from planners.io.reference_xml import (
    REFERENCE_RADIUS,
    VERTEX_TOL,
    ReferenceConfig,
    load_config,
    load_log,
    load_map,
    load_task,
    save_config,
    save_log,
    save_map,
    save_roadmap,
    save_task,
)
from planners.io.yaml_scenario import GridScenario, load_scenario, save_scenario

__all__ = [
    "REFERENCE_RADIUS", "VERTEX_TOL", "AgentTask", "FormatError", "GridScenario",
    "ReferenceConfig", "ScenEntry", "check_task", "load_config", "load_log", "load_map",
    "load_movingai_map", "load_scen", "load_scen_entries", "load_scenario", "load_task",
    "save_config", "save_log", "save_map", "save_movingai_map", "save_roadmap",
    "save_scenario", "save_task",
]  # fmt: skip
