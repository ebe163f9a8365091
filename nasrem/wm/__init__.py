"""World Modeling (NIST TN 1258 §3-§5): the robot model and the support computations, as plain math.

Nothing here imports process, scheduling or shared-memory code: each module is tested without
processes, and the support processes of :mod:`nasrem.wm.nodes` are thin wrappers around it.
"""
