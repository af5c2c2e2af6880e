"""bench/wind_grid.py's journal: each run's line carries the commit it was flown on."""

from __future__ import annotations

import json
from concurrent.futures import Future
from pathlib import Path

from bench import wind_grid


def test_journal_lines_carry_their_commit(tmp_path: Path) -> None:
    path = str(tmp_path / "grid.json.runs.jsonl")
    for key, commit, pttr in (('["a", 1]', "1ce5e76", 0.8), ('["b", 2]', "5a8322c-dirty", 0.9)):
        fut: Future[dict[str, float]] = Future()
        fut.add_done_callback(wind_grid._journal_writer(path, key, commit))
        fut.set_result({"pttr": pttr})
    with open(path, "a", encoding="utf-8") as fh:  # a line from before commits were journalled
        fh.write(json.dumps({"key": '["c", 3]', "metrics": {"pttr": 0.7}}) + "\n")
        fh.write('{"key": "torn')  # an interrupted write
    assert wind_grid.read_commits(path) == {
        '["a", 1]': "1ce5e76",
        '["b", 2]': "5a8322c-dirty",
        '["c", 3]': "?",
    }
    assert wind_grid.read_journal(path)['["b", 2]'] == {"pttr": 0.9}
    assert wind_grid.read_commits(str(tmp_path / "none.jsonl")) == {}
