"""Recording and replay: a run's native recording (``nasrem run --record``) and ``nasrem replay``, which
feeds its sensor stream back through the node set and compares what it decides with what it decided."""
