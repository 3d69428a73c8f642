"""``gcs regress``: 20 scenario files over MAVLink, JUnit XML, the report, --jobs 1 vs 2.

Flights are short (1.6-2 s simulated).  Initial states, seeds, noise, gains, time-tagged
disturbances and reference steps, ramps and sinusoids vary: flown inside the autopilot's
lockstep gate they repeat exactly over MAVLink, so ``--jobs 1`` and ``--jobs 2`` must give
the same summaries, verdicts and PNG bytes.
"""

from __future__ import annotations

import hashlib
import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from support import one_line_error, run_module

REPO = Path(__file__).resolve().parents[2]
WALL_CLOCK = ("wall_time_s", "real_time_factor")
TIMEOUT_S = 280.0


def _scenario(i: int) -> str:
    roll = (i * 7) % 40 - 20
    lines = [f'name = "case-{i:02d}"', f"duration_s = {1.6 + 0.02 * i:.2f}", f"seed = {i}",
             f"noise = {'false' if i % 5 == 0 else 'true'}", "[initial]",
             f"euler_deg = [{roll}.0, {i % 9 - 4}.0, {i % 5 - 2}.0]",
             f"rates_deg_s = [{i % 3 * 10}.0, 0.0, 0.0]", "height_m = 20.0"]
    if i % 4 == 1:
        lines += ["[gains]", "kappa = 0.06"]
    if i % 6 == 2:
        lines += ["[[disturbance]]", "at_s = 1.3", "duration_s = 0.1",
                  "torque_nm = [0.02, 0.0, 0.0]", 'frame = "body"']
    if i % 5 == 3 and i % 6 != 2:  # a reference step, then a yaw sinusoid
        lines += ["[[reference]]", "at_s = 0.5", "euler_deg = [10.0, -5.0, 0.0]",
                  "[[reference]]", "at_s = 1.0",
                  "yaw_deg = { offset = 3.0, amplitude = 3.0, period_s = 4.0 }"]
    if i % 7 == 4:  # a ramp
        lines += ["[[reference]]", "at_s = 0.2", "pitch_deg = { to = 8.0, ramp_s = 0.9 }"]
    # case 07 is asked the impossible: it fails, naming the key
    settle = 0.05 if i == 7 else 3.0
    lines += ["[expect]", f"settle_time_s_max = {settle}", "torque_bound_violations = 0",
              "max_rate_over_rho = 1.0", "no_ground_contact = true"]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("scenarios")
    for i in range(1, 21):
        (out / f"case-{i:02d}.toml").write_text(_scenario(i))
    return out


def _regress(folder: Path | list[Path], out: Path, jobs: int,
             *extra: str) -> tuple[int, str, Path]:
    junit, report = out / "junit.xml", out / "report"
    paths = [str(p) for p in folder] if isinstance(folder, list) else [str(folder)]
    r = run_module("gcs", "regress", *paths, "--jobs", str(jobs), "--junit", str(junit),
                   "--report", str(report), *extra, timeout_s=TIMEOUT_S)
    assert "Traceback" not in r.stderr, r.stderr
    return r.returncode, r.stdout, report


def _comparable(report: Path) -> list[dict]:
    results = json.loads((report / "results.json").read_text())
    for r in results:
        for key in WALL_CLOCK:
            r["summary"].pop(key)
        r.pop("wall_s")
        r.pop("stack_pid")
        r.pop("plot")
        r.pop("tlog")
    return results


def _pngs(report: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(report.glob("*.png"))}


@pytest.fixture(scope="module")
def two_runs(folder: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple]:
    runs = {}
    for jobs in (2, 1):
        out = tmp_path_factory.mktemp(f"jobs{jobs}")
        code, stdout, report = _regress(folder, out, jobs)
        runs[jobs] = (code, stdout, report, out / "junit.xml")
    return runs


def test_junit_xml_and_report(two_runs: dict[int, tuple], folder: Path) -> None:
    code, stdout, report, junit = two_runs[2]
    assert code == 1, stdout  # case 07 failed its expectation
    assert "20 scenario files: 19 passed, 1 failed, 0 not flown" in stdout, stdout
    root = ET.parse(junit).getroot()
    suite = root.find("testsuite")
    assert suite is not None
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("20", "1", "0")
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == [f"case-{i:02d}" for i in range(1, 21)]
    failed = [c for c in cases if c.find("failure") is not None]
    assert [c.get("name") for c in failed] == ["case-07"]
    failure = failed[0].find("failure")
    assert failure is not None
    assert re.fullmatch(r"settle_time_s_max: [\d.]+ s > 0\.05 s: FAIL", failure.get("message"))
    assert "plot: " in (failure.text or "")
    # the report: 20 PNGs, 20 tlogs, indexes naming every flight and linking its figure
    assert len(list(report.glob("*.png"))) == 20
    assert all(p.stat().st_size > 10_000 for p in report.glob("*.png"))
    assert len(list((report / "tlogs").glob("*.tlog"))) == 20
    md = (report / "index.md").read_text()
    page = (report / "index.html").read_text()
    for i in range(1, 21):
        assert f"![case-{i:02d}](case-{i:02d}.png)" in md
        assert f'src="case-{i:02d}.png"' in page
    assert "settle_time_s_max" in md and "FAIL" in page


def test_jobs_1_and_2_give_identical_results(two_runs: dict[int, tuple]) -> None:
    (code1, _, report1, _), (code2, _, report2, _) = two_runs[1], two_runs[2]
    assert code1 == code2 == 1
    one, two = _comparable(report1), _comparable(report2)
    assert [r["verdicts"] for r in one] == [r["verdicts"] for r in two]
    assert one == two
    assert _pngs(report1) == _pngs(report2)
    # one persistent stack per worker, never restarted between its flights
    pids = {jobs: {r["stack_pid"] for r in json.loads((report / "results.json").read_text())}
            for jobs, report in ((1, report1), (2, report2))}
    assert len(pids[1]) == 1 and 1 <= len(pids[2]) <= 2, pids
    assert None not in pids[1] | pids[2]
    # and the figures are the flights': the settle times differ between the files
    assert len({r["summary"]["settle_time_euler_s"] for r in one}) > 5


def test_in_process_gives_the_same_verdicts(two_runs: dict[int, tuple], folder: Path,
                                            tmp_path: Path) -> None:
    # a few files (their plots cost more than the flights): the failing one, disturbances
    some = [folder / f"case-{i:02d}.toml" for i in (3, 7, 8, 14, 20)]
    code, stdout, report = _regress(some, tmp_path, 2, "--in-process")
    assert code == 1, stdout
    assert not (report / "tlogs").exists()
    mavlink = {r["stem"]: [(v["key"], v["passed"]) for v in r["verdicts"]]
               for r in _comparable(two_runs[2][2]) if Path(r["file"]) in some}
    local = {r["stem"]: [(v["key"], v["passed"]) for v in r["verdicts"]]
             for r in _comparable(report)}
    assert local == mavlink


def test_a_bad_file_is_one_line_naming_file_and_key(folder: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text((folder / "case-01.toml").read_text().replace("settle_time_s_max",
                                                                 "settle_time_max"))
    r = run_module("gcs", "regress", str(folder / "case-01.toml"), str(bad), "--jobs", "1")
    assert r.returncode == 2
    assert re.search(r"bad\.toml: expect\.settle_time_max: unknown key", one_line_error(r))
    r = run_module("gcs", "regress", str(tmp_path / "missing"))
    assert r.returncode == 2 and "no such scenario file or folder" in one_line_error(r)
    r = run_module("gcs", "regress", str(folder), "--jobs", "0")
    assert r.returncode == 2 and "--jobs" in r.stderr


def _docs_example() -> str:
    text = (REPO / "docs" / "scenario_files.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    assert blocks, "docs/scenario_files.md has no ```toml example"
    return blocks[0]


def test_a_file_written_from_the_docs_flies_and_a_wrong_key_is_named(tmp_path: Path) -> None:
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "example.toml").write_text(_docs_example())
    r = run_module("gcs", "regress", str(docs), "--jobs", "1", "--junit",
                   str(tmp_path / "j.xml"), timeout_s=TIMEOUT_S)
    assert r.returncode in (0, 1), r.stderr
    case = ET.parse(tmp_path / "j.xml").getroot().find("testsuite/testcase")
    assert case is not None and case.find("error") is None, r.stdout
    judged = (case.findtext("system-out") or "").splitlines()
    assert judged and all(re.search(r": (pass|FAIL)$", line) for line in judged
                          if not line.startswith(("plot:", "tlog:")))
    wrong = tmp_path / "wrong"
    wrong.mkdir()
    (wrong / "example.toml").write_text(_docs_example().replace("[expect]",
                                                                "[expect]\nsettle_s_max = 1.0"))
    r = run_module("gcs", "regress", str(wrong), "--jobs", "1")
    assert r.returncode == 2
    assert "expect.settle_s_max: unknown key" in one_line_error(r)
