"""Schemathesis fuzzes the console's OpenAPI document, as served, against the app on the
simulated bench over real HTTP (uvicorn, one keep-alive session): at least 1,000 generated
requests, valid and invalid, and none may give a server error, break its documented schema,
answer with an undocumented status code or content type, or take invalid data.

The bench has a small collected dataset, an active SSM model and one stored trial (so reads
find rows), then the e-stop is latched: every job-starting operation (trials, collections,
training, experiments) is checked all the way to the latch and refused there (409), so no
job runs and each request stays cheap. Excluded: ``POST /estop/reset`` (it would unlatch)
and ``GET /stream`` (without ``max_events`` it never ends). What a request changes is put
back after it (see :func:`restore`), so every case meets the same state.

Generation is derandomized (Hypothesis' fixed seed, no example database): the same cases are
sent on every run. What still varies: the answers' times, the bench's rig time and the
order of the threads' log lines; none of it changes a check's verdict.
"""

from __future__ import annotations

import contextlib
import shutil
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import requests
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from live_console import LiveConsole, live_console

pytestmark = pytest.mark.slow

pytest.importorskip("hardware.plant")
pytest.importorskip("controllers.training")
schemathesis = pytest.importorskip("schemathesis")

from schemathesis.checks import not_a_server_error  # noqa: E402
from schemathesis.generation import GenerationMode  # noqa: E402
from schemathesis.specs.openapi.checks import (  # noqa: E402
    content_type_conformance,
    negative_data_rejection,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from hardware.dataset import Dataset  # noqa: E402
from server.db.tables import DatasetRow, ModelRow  # noqa: E402

API = "/api/v1"
EXCLUDED = {
    f"POST {API}/estop/reset": "it unlatches the e-stop, and every job operation would run",
    f"GET {API}/stream": "without max_events the stream never ends",
}
EXAMPLES = 60  # per operation with inputs (one without inputs has one case)
IMPORT_EXAMPLES = 20  # each valid one starts the import's child process
MIN_REQUESTS = 1000
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_schema_conformance, response_headers_conformance, negative_data_rejection]
FUZZ_SETTINGS = settings(derandomize=True, database=None, deadline=None,
                         phases=[Phase.explicit, Phase.generate],
                         suppress_health_check=list(HealthCheck))


@schemathesis.serializer("text/csv")
def _csv(_ctx: Any, value: Any) -> bytes:
    """The import's body: a generated string as UTF-8 (anything else, for invalid cases, as
    its text)."""
    return (value if isinstance(value, str) else repr(value)).encode("utf-8", "surrogatepass")


@dataclass
class Baseline:
    """What the fuzzed console holds before each case."""

    models: dict[int, dict[str, Any]] = field(default_factory=dict)  # id -> its row's columns
    active: dict[str, int] = field(default_factory=dict)  # kind -> active model id
    datasets: set[int] = field(default_factory=set)
    backup: Path | None = None  # copies of the models' folders


def _columns(row: Any) -> dict[str, Any]:
    return {c.key: getattr(row, c.key) for c in row.__table__.columns}


def prepare(live: LiveConsole, backup: Path) -> Baseline:
    """A dataset, an active SSM model and a trial (its samples stored, whether or not the
    model reaches the target) on the bench; then latch the e-stop."""
    dataset = live.run_job(f"{API}/datasets/collect", {"trial_sizes": [40, 40], "seed": 3})
    dataset_id = dataset["result"]["dataset_id"]
    live.run_job(f"{API}/models/train", {"dataset_id": dataset_id, "kind": "ssm",
                                         "activate": True})
    registry = live.state.registry
    xy = Dataset.load(registry.artifact_path(registry.get_dataset(dataset_id))).states[:, :2]
    answers = []
    for x_mm, y_mm in xy[np.argsort(np.linalg.norm(xy - xy.mean(axis=0), axis=1))[:10]]:
        r = live.http.post(f"{API}/jobs", json={"target": {"x_mm": float(x_mm),
                                                           "y_mm": float(y_mm)},
                                                "controller": "ssm"})
        answers.append(r.text)
        if r.status_code == 202:  # else refused at submit: the next nearest to the centre
            live.wait_job(r.json()["id"])  # stored with its samples, however it ended
            break
    else:
        raise AssertionError(f"no trial was accepted: {answers}")
    assert live.http.post(f"{API}/estop").status_code == 200
    baseline = Baseline(backup=backup)
    for row in registry.list_models():
        baseline.models[row.id] = _columns(row)
        if row.is_active:
            baseline.active[row.kind] = row.id
        shutil.copytree(registry.artifact_path(row), backup / str(row.id))
    baseline.datasets = {row.id for row in registry.list_datasets()}
    return baseline


def restore(live: LiveConsole, baseline: Baseline) -> None:
    """Put back what a case changed: deleted models (same id, same folder), the active
    models, imported datasets; the e-stop stays latched (its reset is not fuzzed)."""
    registry, db = live.state.registry, live.state.db
    assert live.state.worker.latch.is_set(), "the e-stop came unlatched"
    present = {row.id: row for row in registry.list_models()}
    with db.session() as s:
        for model_id, columns in baseline.models.items():
            if model_id not in present:
                s.add(ModelRow(**{**columns, "is_active": False}))
                folder = registry.data_dir / columns["path"]
                shutil.copytree(baseline.backup / str(model_id), folder, dirs_exist_ok=True)
        for row in s.query(DatasetRow).filter(DatasetRow.id.not_in(baseline.datasets)):
            shutil.rmtree(registry.data_dir / row.path, ignore_errors=True)
            s.delete(row)
    for model_id in baseline.active.values():
        if not (model_id in present and present[model_id].is_active):
            registry.activate(model_id)


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveConsole, Baseline]]:
    root = tmp_path_factory.mktemp("fuzz")
    with live_console(root, simulated_bench=True, bootstrap="off", scene_enabled=False,
                      trial_steps=4) as live:
        backup = root / "backup"
        backup.mkdir()
        yield live, prepare(live, backup)


def _strategy(operation: Any) -> st.SearchStrategy:
    """Valid and invalid cases of `operation`."""
    modes = [operation.as_strategy(GenerationMode.POSITIVE)]
    with contextlib.suppress(Exception):  # nothing of this operation can be made invalid
        modes.append(operation.as_strategy(GenerationMode.NEGATIVE))
    return st.one_of(modes)


def fuzz_operation(operation: Any, live: LiveConsole, baseline: Baseline,
                   session: requests.Session, examples: int) -> tuple[int, list[str]]:
    """Send `examples` generated cases of `operation`; (requests sent, failures)."""
    label = f"{operation.method.upper()} {operation.path}"
    sent, failures = 0, []

    @settings(FUZZ_SETTINGS, max_examples=examples)
    @given(case=_strategy(operation))
    def fuzz(case: Any) -> None:
        nonlocal sent
        sent += 1
        try:
            response = case.call(base_url=live.base_url, session=session, timeout=30)
            case.validate_response(response, checks=CHECKS)
        except (Exception, BaseExceptionGroup) as e:  # schemathesis' FailureGroup is
            # a BaseExceptionGroup; every failure is reported, none stops the run
            failures.append(f"{label}: {type(e).__name__}: {e}"[:1500])
        finally:
            restore(live, baseline)

    fuzz()
    return sent, failures


def test_the_api_keeps_its_contract_under_fuzzing(bench):
    live, baseline = bench
    schema = schemathesis.openapi.from_url(f"{live.base_url}{API}/openapi.json")
    sent: Counter[str] = Counter()
    failures: list[str] = []
    session = requests.Session()  # one keep-alive connection: a reset would show
    for result in schema.get_all_operations():
        operation = result.ok()
        label = f"{operation.method.upper()} {operation.path}"
        if label in EXCLUDED:
            continue
        examples = IMPORT_EXAMPLES if operation.path.endswith("/import") else EXAMPLES
        sent[label], failed = fuzz_operation(operation, live, baseline, session, examples)
        failures += failed
    total = sum(sent.values())
    print(f"\nschemathesis: {total} requests on {len(sent)} operations "
          f"({', '.join(f'{k} {v}' for k, v in sorted(sent.items()))}); "
          f"excluded: {'; '.join(f'{k} ({v})' for k, v in EXCLUDED.items())}")
    assert not failures, f"{len(failures)} failures:\n" + "\n".join(failures[:20])
    assert total >= MIN_REQUESTS
    assert live.http.get(f"{API}/health").json()["estop_latched"] is True
