"""Experiments: one typed, frozen config per command and a ``run_*(config)`` that writes a run folder.

Modules are imported on demand (``from snakenav.experiments.simulate import SimulateConfig``);
importing this package does nothing else.
"""

__all__: list[str] = []
