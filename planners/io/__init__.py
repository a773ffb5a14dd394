"""File formats, one module each: :mod:`planners.io.reference_xml` (the reference CCBS's map,
roadmap, task, config and log files), :mod:`planners.io.movingai` (``.map`` and ``.scen``)
and :mod:`planners.io.yaml_scenario` (our 3D grid scenarios); :mod:`planners.io.common`
holds what they share (:class:`~planners.io.common.FormatError`, the task record)."""
