"""The collection defaults: the trial set that measured best (docs/results.md), not the paper's."""

from __future__ import annotations


def test_collect_command_and_collection_job_default_to_the_set_that_measured_best() -> None:
    import argparse

    from hardware.collect import DEFAULT_TRIAL_SET, TRIAL_SETS, trial_sizes_of
    from server.api.schemas.catalog import DatasetCollect
    from server.commands import collect as collect_command

    parser = argparse.ArgumentParser()
    collect_command.register(parser)
    assert DEFAULT_TRIAL_SET == "paper3x"
    assert trial_sizes_of(parser.parse_args([]).trials) == TRIAL_SETS["paper3x"]
    assert tuple(DatasetCollect().trial_sizes) == TRIAL_SETS["paper3x"]
