"""A bounded schemathesis run against the live server's OpenAPI: no input makes a 5xx."""

import shutil
import signal
import subprocess
import sys
from pathlib import Path

from .conftest import free_port
from .test_live import serve


def test_no_server_errors_on_generated_requests(tmp_path):
    exe = shutil.which("schemathesis") or str(Path(sys.executable).parent / "schemathesis")
    port = free_port()
    proc, base = serve(tmp_path, port)
    try:
        out = subprocess.run(
            [exe, "run", f"{base}/openapi.json", "--checks", "not_a_server_error",
             "--max-examples", "6", "--seed", "7", "--phases", "examples,fuzzing,stateful",
             "--request-timeout", "30"],
            capture_output=True, text=True, timeout=600)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    summary = out.stdout[-3000:]
    assert "Server error" not in out.stdout, summary
    assert out.returncode == 0, summary
    assert "Tested:" in out.stdout
