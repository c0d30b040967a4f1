"""Model-based and heuristic solver families; each returns a sagin-plan/1 plan scored by sagin_bench.evaluate."""
