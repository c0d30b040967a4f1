"""The model's physics, M1..M17, written once and batched over leading dimensions (torch).

One concept per module: ``kinematics`` (M1-M5), ``energy`` (M6-M7), ``antenna`` (M8),
``blockage`` (M9), ``ris`` (M11-M13), ``link`` (M10, M14, M15), ``scheduling`` (M16, M17).
``sagin_bench.system`` composes them for one scenario instance.
"""
