"""The model's physics, M1..M17 and the cells' M25-M27, written once and batched over leading dimensions (torch).

One concept per module: ``kinematics`` (M1-M5), ``energy`` (M6-M7), ``antenna`` (M8),
``blockage`` (M9), ``ris`` (M11-M13, per-cell averaging M27), ``link`` (M10, M14, M15, M27),
``scheduling`` (M16, M17, M26).
``sagin_bench.system`` composes them for one scenario instance.
"""
