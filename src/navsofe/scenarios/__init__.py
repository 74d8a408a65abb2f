"""Scenario files and processing configurations: the shipped library, the loader that turns a
scenario TOML into a :class:`Scenario` (models built through the registry, the files they need
read here), and the processing configurations of recorded data (config -> settings and data
objects for :func:`navsofe.ins.process`). Public names (imported on first use) are listed in
``__all__``.
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "loader": ("load_scenario", "build_scenario", "resolve_scenario_path", "Scenario", "RunSettings"),
    "catalog": ("list_scenarios", "library_dir"),
    "processing": ("load_config", "process_settings", "read_inputs", "run_process", "resolve_config"),
    "user_data": ("process", "ProcessRun", "evaluate_run", "read_reference", "config_from_mapping"),
})
