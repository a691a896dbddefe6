"""The ``handhull.*`` operators, one module per step of the panel: ``rig``, ``cameras``,
``silhouettes``, ``estimate``, ``shape`` (Fit Hand Shape), ``results``, ``animation``,
``realcams`` (real cameras); ``base`` holds what they share (poll refusals, error reports,
the long-job operator).
"""
