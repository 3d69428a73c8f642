"""The packaged stack: no generated dialect cache in the wheel or sdist; a wheel installed
outside the repository runs the demo.

Nothing is downloaded: the wheel is built with the setuptools of the running environment
(no build isolation, no index). A copy of the source tree is built, so the checkout gets no
build/ directory, and a stale cache entry (and an egg-info manifest listing it) is planted in
the copy so that the exclusion is checked whatever the checkout's own cache holds.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import textwrap
import tomllib
import venv
import zipfile
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from mavlink_dialect import _codegen

REPO = Path(__file__).resolve().parents[2]
NOT_COPIED = {".git", ".venv", "build", "dist", "logs", "out", "tests", "bench", "docs"}
STALE_ENTRY = "mavlink_dialect/_generated/0123456789abcdef0123/bounded_attitude.py"
PACKAGE_DATA = {
    p.relative_to(REPO).as_posix()
    for pattern in ("airframe/vehicles/*.toml", "mavlink_dialect/xml/*.xml")
    for p in REPO.glob(pattern)
}


def _ignore(directory: str, names: list[str]) -> set[str]:
    top = Path(directory) == REPO
    return {
        n
        for n in names
        if (top and n in NOT_COPIED)
        or n in {"__pycache__", ".pytest_cache", ".ruff_cache", ".hypothesis"}
    }


def _run(args: list[str | Path], **kwargs: object) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [str(a) for a in args], capture_output=True, text=True, timeout=120, **kwargs
    )
    assert proc.returncode == 0, f"{args} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


def _can_bdist_wheel() -> bool:
    # Registered by setuptools >= 70.1 itself, or by the wheel package.
    return any(ep.name == "bdist_wheel" for ep in entry_points(group="distutils.commands"))


def _record_line(root: Path, path: Path) -> str:
    data = path.read_bytes()
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{path.relative_to(root).as_posix()},sha256={digest},{len(data)}"


def _entry_points_txt(pyproject: Path) -> str:
    """The dist-info ``entry_points.txt`` of ``[project.entry-points.*]`` (the pytest plugin)."""
    groups = tomllib.loads(pyproject.read_text())["project"].get("entry-points", {})
    return "".join(
        f"[{group}]\n" + "".join(f"{name} = {value}\n" for name, value in eps.items()) + "\n"
        for group, eps in groups.items()
    )


def _build_wheel(src: Path, out: Path) -> Path:
    """Build the wheel offline; returns its path.

    With pip's ``wheel`` command where the environment's setuptools has bdist_wheel (setuptools
    70.1 or the wheel package). Otherwise (a fresh venv: setuptools 65 alone) the wheel is
    zipped from what setuptools' build_py selects, which is what bdist_wheel would zip.
    """
    if _can_bdist_wheel():
        args = ["-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index"]
        _run([sys.executable, *args, "-w", out, src])
        return next(out.glob("*.whl"))
    lib = out / "lib"
    _run(
        [sys.executable, "-c", "import setuptools; setuptools.setup()", "build_py", "-d", lib],
        cwd=src,
    )
    info = lib / "bounded_attitude_stack-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: bounded-attitude-stack\nVersion: 0.1.0\n"
    )
    (info / "WHEEL").write_text(
        "Wheel-Version: 1.0\nGenerator: test_packaging\nRoot-Is-Purelib: true\nTag: py3-none-any\n"
    )
    (info / "entry_points.txt").write_text(_entry_points_txt(src / "pyproject.toml"))
    files = sorted(p for p in lib.rglob("*") if p.is_file())
    (info / "RECORD").write_text(
        "".join(f"{_record_line(lib, p)}\n" for p in files) + f"{info.name}/RECORD,,\n"
    )
    wheel = out / "bounded_attitude_stack-0.1.0-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in [*files, info / "RECORD"]:
            archive.write(path, path.relative_to(lib).as_posix())
    return wheel


@pytest.fixture(scope="module")
def source_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = tmp_path_factory.mktemp("src") / "stack"
    shutil.copytree(REPO, src, ignore=_ignore)
    stale = src / STALE_ENTRY
    stale.parent.mkdir(parents=True, exist_ok=True)
    stale.write_text("# a stale generated module\nx = 1\n")
    # An editable install leaves an egg-info whose SOURCES.txt setuptools reads back (no VCS
    # plugin): an earlier build's manifest listing the cache must not bring it back.
    sources = src / "bounded_attitude_stack.egg-info" / "SOURCES.txt"
    sources.parent.mkdir(exist_ok=True)
    with sources.open("a") as manifest:
        manifest.write(f"{STALE_ENTRY}\n")
    return src


def test_sdist_has_no_generated_cache(source_copy: Path, tmp_path: Path) -> None:
    code = f"from setuptools import build_meta; build_meta.build_sdist({str(tmp_path)!r})"
    _run([sys.executable, "-c", code], cwd=source_copy)
    with tarfile.open(next(tmp_path.glob("*.tar.gz"))) as archive:
        names = {name.split("/", 1)[-1] for name in archive.getnames()}
    assert not [n for n in names if "_generated" in n]
    assert PACKAGE_DATA <= names and "mavlink_dialect/_codegen.py" in names


def test_wheel_installed_outside_repository_runs_demo(source_copy: Path, tmp_path: Path) -> None:
    wheel = _build_wheel(source_copy, tmp_path / "dist")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert not [n for n in names if "_generated" in n]
    assert len(PACKAGE_DATA) >= 3 and PACKAGE_DATA <= names

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    install = ["-m", "pip", "--python", python, "install", "-q", "--no-deps", "--no-index"]
    _run([sys.executable, *install, wheel])
    site = Path(
        _run(
            [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]
        ).stdout.strip()
    )
    assert (site / "mavlink_dialect" / "xml" / "bounded_attitude.xml").is_file()

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    env = {k: v for k, v in os.environ.items() if k != _codegen.CACHE_DIR_ENV}
    # The dependencies (pymavlink, numpy, ...) from this environment, not the repository:
    # .pth files (the editable install's finder) are not run for PYTHONPATH entries.
    env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    where = _run(
        [python, "-c", "import airframe, gcs, mavlink_dialect as m; print(m.__file__)"],
        cwd=run_dir,
        env=env,
    ).stdout.strip()
    assert Path(where).is_relative_to(site), where

    fly = _run(
        [python, "-m", "gcs", "fly", "paper-stabilization", "--json", "-"], cwd=run_dir, env=env
    )
    summary = json.loads(fly.stdout)
    # The demo's figure (step 117 at 76 Hz, printed as 1.539474); 1e-5 s is far below one
    # step (13 ms): it only absorbs float noise in how the time stamps are summed.
    assert summary["settle_time_euler_s"] == pytest.approx(1.539474, abs=1e-5)
    assert summary["torque_bound_violations"] == 0
    # The bindings were generated into the user cache, nothing into site-packages.
    assert list((tmp_path / "cache" / "mavlink_dialect").glob("*/bounded_attitude.py"))
    assert not (site / "mavlink_dialect" / "_generated").exists()


def test_cache_order_source_tree_and_installed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(_codegen.CACHE_DIR_ENV, raising=False)
    monkeypatch.setattr(_codegen, "_user_cache_dir", lambda: tmp_path / "user")
    tree = tmp_path / "checkout" / "mavlink_dialect" / "_generated"
    monkeypatch.setattr(_codegen, "_PACKAGE_CACHE", tree)
    assert _codegen.cache_dirs() == [tree, tmp_path / "user"]
    installed = tmp_path / "lib" / "python3.11" / "site-packages" / "mavlink_dialect" / "_generated"
    monkeypatch.setattr(_codegen, "_PACKAGE_CACHE", installed)
    assert _codegen.cache_dirs() == [tmp_path / "user", installed]


PLUGIN_TESTS = """
def test_stabilises(sitl_fly):
    flight = sitl_fly("paper-stabilization", duration_s=3.0,
                      expect={"final_error_deg_max": 10.0})
    assert flight.passed, flight.report()
    assert flight.tlog_path.stat().st_size > 1000


def test_settles_too_slowly(sitl_fly):
    flight = sitl_fly("paper-stabilization", duration_s=2.0,
                      expect={"settle_time_s_max": 0.5})
    assert flight.passed, flight.report()
"""


def test_wheel_pytest_plugin_in_a_fresh_venv(source_copy: Path, tmp_path: Path) -> None:
    wheel = _build_wheel(source_copy, tmp_path / "dist")
    with zipfile.ZipFile(wheel) as archive:
        [info] = [n for n in archive.namelist() if n.endswith(".dist-info/entry_points.txt")]
        assert "[pytest11]" in archive.read(info).decode()
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps",
          "--no-index", wheel])
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]
                     ).stdout.strip())
    # The dependencies (pytest, numpy, pymavlink, ...) from this environment, put AFTER the
    # venv's own site-packages by a .pth line: the wheel's metadata (its pytest11 entry
    # point) is the one found, not this checkout's editable install.
    (site / "zz_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if k not in (_codegen.CACHE_DIR_ENV, "PYTHONPATH")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    project = tmp_path / "project"
    project.mkdir()
    (project / "test_vehicle.py").write_text(textwrap.dedent(PLUGIN_TESTS))
    where = _run([python, "-c", "from importlib.metadata import entry_points as e; "
                  "import gcs.pytest_plugin as p; "
                  "print(p.__file__, [x.value for x in e(group='pytest11', name='sitl')])"],
                 cwd=project, env=env).stdout
    assert str(site / "gcs" / "pytest_plugin.py") in where and "gcs.pytest_plugin" in where
    proc = subprocess.run(
        [python, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--basetemp",
         project / "tmp"], cwd=project, env=env, capture_output=True, text=True, timeout=240)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert "1 failed, 1 passed" in out, out
    assert "settle_time_s_max: 1.539 s > 0.5 s: FAIL" in out, out
    plots = re.findall(r"plot: (\S+\.png)", out)
    assert len(plots) == 1, out
    assert Path(plots[0]).is_file() and Path(plots[0]).is_relative_to(project / "tmp")
