import time
import tomllib

from agents.train import load_config
from sonar_env.cli import bench_env


def test_steps_timed_in_turns_each_get_their_rate():
    def fast():
        pass

    def slow():
        time.sleep(0.002)

    rates = bench_env.alternating_steps_per_s({"fast": fast, "slow": slow}, 0.05, chunk=2)
    assert set(rates) == {"fast", "slow"}
    assert rates["fast"] > 2 * rates["slow"] > 0


def test_the_train_config_without_bc_round_trips_through_toml():
    cfg = load_config(None)
    cfg.pop("bc", None)
    assert tomllib.loads(bench_env._toml(cfg)) == cfg
