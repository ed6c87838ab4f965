"""Server settings: command-line flags, or environment variables ``COVCON_*``."""

from __future__ import annotations

import importlib.util
import ipaddress
from pathlib import Path

from pydantic import Field, ValidationInfo, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from covcon.sim import CLUSTER_EXTRA

__all__ = ["Settings", "is_loopback"]


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Settings(BaseSettings):
    """Everything ``covcon serve`` can be told (flags override ``COVCON_<NAME>``)."""

    model_config = SettingsConfigDict(env_prefix="COVCON_", extra="forbid")

    host: str = Field("127.0.0.1", description="address to listen on")
    port: int = Field(8000, ge=0, le=65535, description="REST / console port (0: any free)")
    db: Path = Field(Path("covcon.sqlite"), description="SQLite file (default in the working "
                     "directory)")
    token: str | None = Field(None, description="bearer token for mutating routes; required "
                              "when listening beyond loopback")
    read_token: str | None = Field(None, description="a second bearer token that reads "
                                   "(GET routes, the stream) and changes nothing; when set, "
                                   "reads need it or the token also on loopback")
    cors_origins: list[str] = Field(default_factory=list, description="allowed CORS origins; "
                                    "also the only other origins whose pages may send "
                                    "mutating requests or open the stream")
    trusted_hosts: list[str] = Field(default_factory=list, description="more DNS names the "
                                     "server answers to (Host header; beside --host, the "
                                     "loopback names and IP addresses); '*': any")
    default_preset: str | None = Field("demo", description="run created at start-up")
    viser: bool = True
    viser_port: int = Field(8080, ge=0, le=65535)
    foxglove_port: int | None = Field(
        None, ge=0, le=65535, description="port of the live Foxglove WebSocket channel "
        "(covcon serve --foxglove [PORT], default 8765; 0: any free; none: off); beyond "
        "loopback it needs the token")
    zenoh: bool = True
    zenoh_listen: str = "tcp/127.0.0.1:7447"
    zenoh_config: Path | None = Field(None, description="Zenoh JSON5 config for a lab "
                                      "network (TLS, user/password, access control)")
    hold_timeout: float = Field(2.0, gt=0, le=3600, allow_inf_nan=False,
                                description="s without a fresh pose before an external "
                                "agent is commanded to hold")
    max_body_bytes: int = Field(4_000_000, ge=1024, description="request body limit")
    max_live_runs: int = Field(32, ge=1)
    max_sweeps: int = Field(1, ge=1, le=64, description="sweeps that run at once (each a "
                            "process pool); more wait, queued")
    sweep_cluster: str | None = Field(
        None, pattern=r"^(local|[a-z][a-z0-9+]*://\S+)$",
        description="where sweeps run: none, a process pool; 'local', a Dask LocalCluster "
        "started per sweep; tcp://HOST:8786, a running Dask scheduler (pip install "
        "covcon[cluster]). Never taken from a request")
    engine_threads: int | None = Field(
        None, ge=1, le=256, description="numba threads of each live run's engine process; "
        "none (the default): automatic, COVCON_THREADS where set, else the usable cores "
        "the other processes (the other runs' engines among them) leave free "
        "(sim.ThreadFit)")
    scenario_budget_s: float = Field(10.0, gt=0, le=600, allow_inf_nan=False,
                                     description="s an uploaded scenario may take to parse "
                                     "and build before it is refused (413)")

    # the retention policy (server/store/_retention.py, docs/storage.md)
    retention: bool = Field(True, description="apply the retention policy in the "
                            "background (off: keep every stored step; covcon db prune "
                            "still applies it)")
    retention_full_runs: int = Field(3, ge=0, le=1_000_000, description="the newest runs "
                                     "kept as stored, however old their steps")
    retention_tail_s: float = Field(300.0, ge=0, le=1e9, allow_inf_nan=False,
                                    description="s of run time at the end of every run "
                                    "epoch kept as stored")
    retention_rate_hz: float = Field(1.0, gt=0, le=1e6, allow_inf_nan=False,
                                     description="Hz of run time the older steps of the "
                                     "other runs are thinned to (metrics and trajectory)")
    retention_run_cap_mb: float | None = Field(
        500.0, ge=0, allow_inf_nan=False, description="MB (10^6 bytes) one run's steps may "
        "take before its early part is thinned further (0 or none: no cap)")
    retention_file_cap_mb: float | None = Field(
        2000.0, ge=0, allow_inf_nan=False, description="MB (10^6 bytes) the database's data "
        "may take before the oldest ended runs are thinned further (0 or none: no cap)")
    retention_interval_s: float = Field(60.0, ge=1, le=86_400, allow_inf_nan=False,
                                        description="s between two retention passes")

    @field_validator("token", "read_token")
    @classmethod
    def _token(cls, v: str | None, info: ValidationInfo) -> str | None:
        if v is not None and len(v) < 16:
            raise ValueError(f"COVCON_{str(info.field_name).upper()} must be at least 16 "
                             f"characters")
        return v

    @property
    def reads_need_token(self) -> bool:
        """Beyond loopback (or with a read token set) reads need a token too."""
        return not is_loopback(self.host) or self.read_token is not None

    @property
    def view_read_only(self) -> bool:
        """The 3D view offers no edits when a token guards them, or beyond loopback."""
        return self.token is not None or not is_loopback(self.host)

    @field_validator("sweep_cluster")
    @classmethod
    def _cluster(cls, v: str | None) -> str | None:
        if v is not None and importlib.util.find_spec("distributed") is None:
            raise ValueError(f"a Dask cluster needs dask[distributed]: {CLUSTER_EXTRA}")
        return v

    def check(self) -> None:
        """Refuse to serve beyond loopback without a token, or a read token without one."""
        if self.read_token is not None and self.token is None:
            raise ValueError("COVCON_READ_TOKEN needs COVCON_TOKEN (what else may change "
                             "things?)")
        if not is_loopback(self.host) and not self.token and self.foxglove_port is not None:
            raise ValueError(f"--foxglove on --host {self.host} (not loopback) needs "
                             f"COVCON_TOKEN (16+ characters): the Foxglove SDK's server has "
                             f"no authentication of its own, so CovCon asks its clients for "
                             f"the token")
        if not is_loopback(self.host) and not self.token:
            raise ValueError(f"--host {self.host} is not loopback: set COVCON_TOKEN (16+ "
                             f"characters) so mutating requests need a bearer token")
