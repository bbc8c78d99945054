"""schemathesis: generated requests against the OpenAPI schema, responses validated against it.

Each operation is driven with Hypothesis directly (``operation.as_strategy()``), which works with any
pytest version; examples are bounded so the whole module runs in well under a minute.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from service.app import create_app
from service.deps import Settings

OPERATIONS = sorted((path, method.upper())
                    for path, item in create_app(Settings(runs_dir=Path("."))).openapi()["paths"].items()
                    for method in item)
MAX_EXAMPLES = int(__import__("os").environ.get("ST_MAX_EXAMPLES", "25"))


@pytest.fixture(scope="module")
def api_schema(runs_tree, tmp_path_factory):
    """The app's OpenAPI schema, loaded from the ASGI app over the shared runs directory."""
    app = create_app(Settings(runs_dir=runs_tree, cache_dir=tmp_path_factory.mktemp("st-cache"),
                              refresh_interval_s=1.0))
    return schemathesis.openapi.from_asgi("/openapi.json", app)


def test_every_api_operation_is_covered():
    assert ("/api/runs", "GET") in OPERATIONS and len(OPERATIONS) == 11


@pytest.mark.parametrize(("path", "method"), OPERATIONS, ids=[f"{m} {p}" for p, m in OPERATIONS])
def test_operation_conforms_to_the_schema(api_schema, path, method):
    operation = api_schema[path][method]

    @given(case=operation.as_strategy())
    @settings(max_examples=MAX_EXAMPLES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    def check(case):
        case.call_and_validate()

    check()
