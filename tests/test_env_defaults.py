"""One set of environment defaults across sagin_v0 / parallel_env, SaginTorchRLEnv and the BenchMARL task; the
PettingZoo-style sagin_v0 module; and the python blocks of docs/marl.md and README.md (if any), run as written."""

import re
import warnings
from pathlib import Path

import pytest
from pettingzoo.test import api_test, parallel_api_test
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from agents.mappo import MappoConfig
from agents.solver import QUICK
from sagin_bench import sagin_v0
from sagin_bench.env import defaults
from sagin_bench.scenario.splits import split_of

ROOT = Path(__file__).resolve().parents[1]


def _options(env) -> tuple:
    return (env.scenario.family, env.scenario.instance, env.core.options.ris_mode, env.core.options.observation,
            env.core.options.action_format)


def test_the_defaults_are_what_the_committed_policies_train_in() -> None:
    ours = (defaults.RIS_MODE, defaults.OBSERVATION, defaults.ACTION_FORMAT)
    mappo = MappoConfig()
    assert ours[:2] == (QUICK.ris_mode, QUICK.observation)
    assert ours == (mappo.ris_mode, mappo.observation, mappo.action_format)
    assert split_of(defaults.INSTANCE) == "training"


def test_parallel_env_torchrl_env_and_benchmarl_task_share_the_defaults() -> None:
    expected = (defaults.SCENARIO, defaults.INSTANCE, defaults.RIS_MODE, defaults.OBSERVATION,
                defaults.ACTION_FORMAT)
    assert expected == ("paper", 1000, "aligned", "extended", "box")
    assert _options(sagin_v0.parallel_env()) == expected
    pytest.importorskip("torchrl")
    from sagin_bench.env.benchmarl_task import SaginTask, SaginTaskConfig
    from sagin_bench.env.torchrl_env import SaginTorchRLEnv

    assert _options(SaginTorchRLEnv(num_envs=1)) == expected
    cfg = SaginTaskConfig()
    assert (cfg.instance, cfg.ris_mode, cfg.observation) == expected[1:4]
    env = SaginTask()                                            # the task's env, as BenchMARL builds it
    assert _options(env.get_env_fun(1, True, 0, "cpu")()) == expected


def test_sagin_v0_ships_parallel_env_env_and_raw_env() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                          # PettingZoo's advice to prefer Dict spaces
        parallel_api_test(sagin_v0.parallel_env(instance=0), num_cycles=20)
        api_test(sagin_v0.env(scenario="paper", instance=0), num_cycles=20)
    assert isinstance(sagin_v0.env(), OrderEnforcingWrapper)
    raw = sagin_v0.raw_env(action_format="dict", ris_mode="gradient")
    assert not isinstance(raw, OrderEnforcingWrapper) and raw.unwrapped.core.options.ris_mode == "gradient"
    assert raw.metadata["name"] == "sagin_v0"


def _blocks(path: Path) -> dict[str, str]:
    """The ```python blocks of a document, by their first-line name (``# snippet: NAME``), or by number."""
    blocks = re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)
    named = {}
    for i, block in enumerate(blocks):
        head = re.match(r"# snippet: (\S+)\n", block)
        named[head.group(1) if head else f"block{i}"] = block
    return named


@pytest.mark.parametrize("name", ["pettingzoo", "aec", "torchrl"])
def test_the_marl_docs_snippets_run_as_written(name: str) -> None:
    if name == "torchrl":
        pytest.importorskip("torchrl")
    blocks = _blocks(ROOT / "docs" / "marl.md")
    assert name in blocks, f"docs/marl.md must hold a python block starting '# snippet: {name}'"
    exec(compile(blocks[name], f"docs/marl.md:{name}", "exec"), {})


def test_every_readme_python_block_runs_as_written() -> None:
    blocks = _blocks(ROOT / "README.md")       # none today: the README links docs/marl.md's snippets instead
    for name, block in blocks.items():
        exec(compile(block, f"README.md:{name}", "exec"), {})
