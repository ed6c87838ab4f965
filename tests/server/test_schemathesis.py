"""Schemathesis against a live ``covcon serve``'s OpenAPI: every phase (examples, coverage,
fuzzing, and stateful on the schema's links, so edits and exports reach real runs, agents
and epochs), at least 25 examples per operation, and a seed that changes with the date
(printed; ``COVCON_SCHEMATHESIS_SEED=N`` replays one; fixed under ``CI=true``). No response
is a 5xx and every documented one conforms to its schema. ``_schemathesis_hooks.py`` keeps
the work per request (steps, sweep seeds) small enough for CI."""

import os
import re
import shutil
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

import pytest

from .conftest import free_port, start_server, stop_server

pytestmark = pytest.mark.slow  # fuzzes a real server (not in scripts/test --quick)

MAX_EXAMPLES = 25
CI_SEED = 20260101  #: the seed under CI=true (COVCON_SCHEMATHESIS_SEED still overrides it)
HOOKS = Path(__file__).with_name("_schemathesis_hooks.py")
# stateful scenarios long enough to go run -> state -> agent / link edits -> exports
CONFIG = "[phases.stateful]\nmax-steps = 12\n"


def test_generated_requests_get_no_server_error_and_match_the_schema(tmp_path, monkeypatch):
    exe = shutil.which("schemathesis") or str(Path(sys.executable).parent / "schemathesis")
    # CI: one fixed seed, so a red run replays; elsewhere the date's, to explore over days
    ci = os.environ.get("CI", "").lower() in ("1", "true")
    seed = int(os.environ.get("COVCON_SCHEMATHESIS_SEED")
               or (CI_SEED if ci else date.today().strftime("%Y%m%d")))
    print(f"schemathesis seed {seed} (COVCON_SCHEMATHESIS_SEED={seed} replays it)")
    # fewer live runs than the default 32: each one the fuzzer starts at speed max takes
    # a core until it is stopped or ends
    monkeypatch.setenv("COVCON_MAX_LIVE_RUNS", "6")
    (tmp_path / "schemathesis.toml").write_text(CONFIG)
    proc, base = start_server(tmp_path / "st.sqlite", free_port(), "--no-viser", "--no-zenoh")
    t0 = time.monotonic()
    try:
        out = subprocess.run(
            [exe, "--config-file", str(tmp_path / "schemathesis.toml"), "run",
             f"{base}/openapi.json",
             "--checks", "not_a_server_error,response_schema_conformance",
             "--phases", "examples,coverage,fuzzing,stateful",
             "--max-examples", str(MAX_EXAMPLES), "--seed", str(seed),
             "--request-timeout", "30", "--no-color", "--generation-database", "none"],
            capture_output=True, text=True, timeout=900, cwd=tmp_path,
            env={**os.environ, "SCHEMATHESIS_HOOKS": str(HOOKS)})
    finally:
        stop_server(proc)
    wall = time.monotonic() - t0
    summary = out.stdout[-4000:]
    cases = re.search(r"Test cases:\s*(\d+) generated", out.stdout)
    print(f"schemathesis: {wall:.0f} s, "
          f"{cases.group(1) if cases else '?'} cases generated\n{summary}")
    if "Stateful" not in out.stdout:
        pytest.fail(f"no stateful phase ran (links not found?)\n{summary}")
    assert "Server error" not in out.stdout, summary
    assert out.returncode == 0, summary
