"""sagin_bench: one shared model, one strict judge, many solver families.

The core package holds the scenario/physics library, the public file formats and the
evaluator. It never imports a solver family (see docs/architecture.md).
"""

__version__ = "0.1.0"
