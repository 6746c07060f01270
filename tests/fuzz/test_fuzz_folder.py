"""The output folder primitives: one-rename swaps, the folder lock and stale staging (issue 12, items 3, 5, 9)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from evocad.app.folder import FolderLock, check_output_path, clean_stale, commit, new_staging, staging_prefix, swappable
from evocad.errors import ExportError


def _stage(target, files):
    s = new_staging(target)
    for name, text in files.items():
        (s / name).write_text(text)
    return s


def test_missing_folder_appears_whole_with_one_rename(tmp_path):
    target = tmp_path / "a" / "b" / "out"
    s = _stage(target, {"x.step": "1", "x.json": "2"})
    assert s.parent == tmp_path  # staged beside the nearest existing folder, nothing else created yet
    commit(s, target)
    assert sorted(p.name for p in target.iterdir()) == ["x.json", "x.step"]
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_existing_folder_is_swapped_keeping_other_files(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    (target / "x.step").write_text("old")
    (target / "other.txt").write_text("keep")
    ino = (target / "other.txt").stat().st_ino
    s = _stage(target, {"x.step": "new"})
    assert swappable(target)
    commit(s, target)
    assert (target / "x.step").read_text() == "new" and (target / "other.txt").read_text() == "keep"
    assert (target / "other.txt").stat().st_ino == ino  # kept by hard link, not copied
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # the old set is gone, no staging left


def test_commit_refuses_to_replace_an_input(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    mesh = target / "d.stl"
    mesh.write_text("mesh")
    s = _stage(target, {"d.stl": "output"})
    with pytest.raises(ExportError, match=r"refusing to overwrite input file .*d.stl"):
        commit(s, target, protect=[mesh])
    assert mesh.read_text() == "mesh"


def test_folder_holding_the_working_folder_is_updated_in_place(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    s = _stage(tmp_path, {"x.step": "new"})
    assert not swappable(tmp_path)
    commit(s, tmp_path)
    assert (tmp_path / "x.step").read_text() == "new" and os.getcwd() == str(tmp_path)


@pytest.mark.parametrize("raw,pattern", [
    ("", r"-o/--output is empty"),
    ("   ", r"-o/--output is empty"),
    ("f.txt", r"output f.txt exists and is not a folder"),
    ("f.txt/sub", r"f.txt is a file, not a folder"),
    ("x" * 300, r"longer than 255 bytes"),
])
def test_bad_output_paths(tmp_path, monkeypatch, raw, pattern):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "f.txt").write_text("keep")
    with pytest.raises(ExportError, match=pattern):
        check_output_path(raw)


def test_unwritable_place_is_found_by_the_staging_probe():
    target = check_output_path("/proc/evocad-fuzz")
    with pytest.raises(ExportError, match=r"cannot write the output folder /proc/evocad-fuzz"):
        new_staging(target)


def test_stale_staging_is_cleaned_under_the_lock(tmp_path):
    target = tmp_path / "out"
    stale = [new_staging(target) for _ in range(2)]
    (stale[0] / "big.stl").write_bytes(b"x" * 1000)
    other = tmp_path / ".other.staging.keep"
    other.mkdir()
    with FolderLock(target):
        gone = clean_stale(target)
    assert sorted(gone) == sorted(stale) and other.exists()
    assert all(p.name.startswith(staging_prefix(target)) for p in gone)


def test_a_second_lock_on_the_same_folder_is_refused_across_processes(tmp_path):
    target = tmp_path / "out"
    code = textwrap.dedent(f"""
        import sys, time
        from evocad.app.folder import FolderLock
        with FolderLock({str(target)!r}):
            print("locked", flush=True)
            sys.stdin.readline()
    """)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    holder = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(ExportError, match=rf"another evocad job \(pid {holder.pid}\) is writing into {target}"):
            FolderLock(target).acquire()
    finally:
        holder.communicate("\n", timeout=30)
    with FolderLock(target):  # released with its holder
        pass


def test_swap_is_one_rename_not_one_per_file(tmp_path, monkeypatch):
    """An existing folder gets the new set by a single exchange: no per-file rename a crash could split."""
    import evocad.app.folder as folder

    target = tmp_path / "out"
    target.mkdir()
    for n in ("a.step", "a.3mf", "a.json"):
        (target / n).write_text("old")
    s = _stage(target, {"a.step": "new", "a.3mf": "new", "a.json": "new"})
    calls = []
    real = folder._exchange
    monkeypatch.setattr(folder.os, "replace", lambda *a: (_ for _ in ()).throw(AssertionError("per-file replace")))
    monkeypatch.setattr(folder, "_exchange", lambda a, b: (calls.append((a, b)), real(a, b)))
    commit(s, target)
    assert len(calls) == 1 and {p.read_text() for p in target.iterdir()} == {"new"}


def test_failed_swap_leaves_the_old_set_whole(tmp_path, monkeypatch):
    import evocad.app.folder as folder

    target = tmp_path / "out"
    target.mkdir()
    (target / "a.step").write_text("old")
    (target / "a.json").write_text("old")
    s = _stage(target, {"a.step": "new", "a.json": "new"})

    def boom(a, b):
        raise ExportError("disk gone")

    monkeypatch.setattr(folder, "_exchange", boom)
    with pytest.raises(ExportError, match="disk gone"):
        commit(s, target)
    assert {p.read_text() for p in target.iterdir()} == {"old"}
