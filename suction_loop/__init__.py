"""Orchestration: the self-supervised loop (``suction learn``), evaluation (``suction evaluate``)
and the report. It wires the collector, the dataset build, the trainers and the detector
together, so it is the one package that imports all of them (the CLI stays thin)."""
