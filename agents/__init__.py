"""The MARL family: decentralised policies whose greedy rollouts are plans scored by sagin_bench.evaluate."""
