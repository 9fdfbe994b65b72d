"""Study tooling: the simulation harness (``ssmp sim``), evaluation, the paper study, plots,
metrics and benchmarks — the only package that imports both the firmware and the simulator."""
