"""The World Modeling processes of fig. 5: the coordinator and the support processes.

Each is a thin node: it reads records of the global data system, calls the math of :mod:`nasrem.wm`,
and writes records. The math never imports these modules.
"""
