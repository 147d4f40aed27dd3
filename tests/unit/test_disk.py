"""Small files that must survive a full disk (`gridswarm.coordinator.disk`): written whole or not at all, else
somewhere else that is said and found again. A refusing disk is stood in for by a folder that does not exist."""

from __future__ import annotations

import secrets
import shutil
from pathlib import Path

import pytest

from gridswarm.coordinator.disk import DiskError, disk_of, fallback_places, find, write_or_fallback, write_whole


def test_a_whole_file_replaces_the_old_one_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "summary.json"
    target.write_text("old")
    write_whole(target, '{"new": 1}')
    assert target.read_text() == '{"new": 1}' and [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_a_refused_write_names_the_file_the_error_and_the_disk(tmp_path: Path) -> None:
    target = tmp_path / "gone" / "summary.json"
    with pytest.raises(DiskError) as caught:
        write_whole(target, "x")
    text = str(caught.value)
    assert str(target) in text and "ENOENT" in text and disk_of(tmp_path) in text, text
    assert not target.parent.exists()


def test_a_refused_file_goes_elsewhere_says_so_and_is_found_again(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    run_id = f"test-{secrets.token_hex(4)}"
    target = tmp_path / "gone" / "summary.json"
    try:
        where = write_or_fallback(target, '{"ok": true}', run_id)
        assert where == fallback_places(run_id, "summary.json")[0] and where.read_text() == '{"ok": true}'
        assert f"wrote {where} instead" in capsys.readouterr().err
        assert find(target, run_id) == where
        target.parent.mkdir()
        write_whole(target, "{}")
        assert find(target, run_id) == target  # its own place first, once it holds the file
    finally:
        shutil.rmtree(fallback_places(run_id, "summary.json")[0].parent, ignore_errors=True)


def test_the_disk_is_described_in_words_a_user_can_act_on(tmp_path: Path) -> None:
    said = disk_of(tmp_path / "not" / "yet")
    assert said.startswith("the ") and " at /" in said and "free)" in said, said
