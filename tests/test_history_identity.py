"""The comparison history identifies a measurement by its content: the .h5 and .csv copies are one."""

from __future__ import annotations

import json
import shutil

from flexsim.files import history, measurement


def entry(model: str) -> dict:
    return {"model": model, "model_digest": history.model_digest(model, []), "errors": {}, "effects": []}


def test_h5_and_csv_copies_are_one_measurement(tmp_path, shared):
    h5 = shutil.copy(shared / "data" / "example_damped.h5", tmp_path / "run.h5")
    csv = shutil.copy(shared / "data" / "example_damped.csv", tmp_path / "renamed copy.csv")
    archive = tmp_path / history.FILENAME
    assert [e["version"] for e in history.record(archive, h5, entry("nominal"))] == [1]
    # the same model against the CSV copy updates the same entry; another model is version 2 of the same group
    assert [e["version"] for e in history.record(archive, csv, entry("nominal"))] == [1]
    assert [e["version"] for e in history.record(archive, csv, entry("damped"))] == [1, 2]
    assert len(json.loads(archive.read_text())["measurements"]) == 1
    assert history.entries(archive, h5) == history.entries(archive, csv)


def test_other_data_is_another_measurement(tmp_path, shared):
    archive = tmp_path / history.FILENAME
    history.record(archive, shared / "data" / "example_damped.h5", entry("nominal"))
    history.record(archive, shared / "data" / "two_link_example.h5", entry("nominal"))
    assert len(json.loads(archive.read_text())["measurements"]) == 2


def test_an_archive_keyed_by_file_bytes_is_carried_over(tmp_path, shared):
    h5 = shared / "data" / "example_damped.h5"
    archive = tmp_path / history.FILENAME
    old = {"format": history.FORMAT, "format_version": history.VERSION, "measurements": {
        history.file_digest(h5): {"measurement": str(h5), "entries": [{**entry("nominal"), "version": 1}]}}}
    archive.write_text(json.dumps(old))
    assert [e["version"] for e in history.record(archive, h5, entry("damped"))] == [1, 2]
    assert list(json.loads(archive.read_text())["measurements"]) == [
        history.measurement_digest(measurement.read(h5))]
