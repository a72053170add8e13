"""docker-compose.yml parses with the compose tool and describes the multi-machine deployment."""

import json
import shutil
import subprocess

import pytest

from tests.helpers import ROOT


def compose_command() -> list[str] | None:
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return None


def test_compose_file_parses():
    cmd = compose_command()
    if cmd is None:
        pytest.skip("no compose tool: scripts/test.sh installs Debian's docker-compose")
    env = {"DEMOAT_SECRET_KEY": "test", "PATH": "/usr/bin:/bin:/usr/local/bin"}
    out = subprocess.run([*cmd, "config"], cwd=ROOT, capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0, out.stderr
    import yaml  # the compose tool's own dependency is not ours; parse its normalised output

    config = yaml.safe_load(out.stdout)
    services = config["services"]
    assert {"api", "worker-cpu", "worker-gpu", "redis", "postgres"} <= set(services)
    for name in ("api", "worker-cpu", "worker-gpu", "redis", "postgres"):
        assert "healthcheck" in services[name], name
    gpu = services["worker-gpu"]["deploy"]["resources"]["reservations"]["devices"][0]
    assert gpu["capabilities"] == ["gpu"]
    for name in ("api", "worker-cpu", "worker-gpu"):
        env_ = services[name]["environment"]
        assert env_["DEMOAT_BROKER_URL"].startswith("redis://redis")
        assert env_["DEMOAT_DATABASE_URL"].startswith("postgresql+psycopg://")
    missing = subprocess.run(
        [*cmd, "config"], cwd=ROOT, capture_output=True, text=True, env={"PATH": env["PATH"]}, timeout=60
    )
    assert missing.returncode != 0 and "DEMOAT_SECRET_KEY" in missing.stderr + missing.stdout
    json.dumps(config)  # plain data, no YAML-only types
