"""Server settings: command-line flags, or environment variables ``COVCON_*``."""

from __future__ import annotations

import ipaddress
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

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
    cors_origins: list[str] = Field(default_factory=list, description="allowed CORS origins")
    default_preset: str | None = Field("ch3-s1", description="run created at start-up")
    viser: bool = True
    viser_port: int = Field(8080, ge=0, le=65535)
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
    engine_threads: int = Field(1, ge=1, le=256, description="numba threads per run's "
                                "worker (1: runs share the cores instead of fighting over them)")

    @field_validator("token")
    @classmethod
    def _token(cls, v: str | None) -> str | None:
        if v is not None and len(v) < 16:
            raise ValueError("COVCON_TOKEN must be at least 16 characters")
        return v

    def check(self) -> None:
        """Refuse to serve beyond loopback without a token."""
        if not is_loopback(self.host) and not self.token:
            raise ValueError(f"--host {self.host} is not loopback: set COVCON_TOKEN (16+ "
                             f"characters) so mutating requests need a bearer token")
