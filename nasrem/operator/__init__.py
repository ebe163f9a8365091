"""The operator's side (§2.2, §2.4.1) and Level 2's stand-in (§2.3): the operator interface with its
input device, run-time parameter changes (``nasrem set``) and their acknowledgements, and the Prim
level's obstacle parameters."""
