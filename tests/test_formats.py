"""gtg_data/formats.py lists every on-disk format once, and schemas/ documents each with the same version:
the README's "Formats and versions" table row for row, and a format's own schema document where it has one."""

from __future__ import annotations

import json
import re
from pathlib import Path

from gtg_data import formats

SCHEMAS = Path(__file__).resolve().parents[1] / "schemas"


def _readme_table() -> dict[str, tuple[str, str]]:
    """format -> (version, specified in) from schemas/README.md's "Formats and versions" table."""
    text = (SCHEMAS / "README.md").read_text()
    section = text.split("## Formats and versions", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0] not in ("format", "---"):
            assert cells[0] not in rows, f"schemas/README.md lists {cells[0]} twice"
            rows[cells[0]] = (cells[1], cells[3])
    return rows


def test_every_format_is_in_the_schemas_table_with_its_version_and_nothing_else():
    table = _readme_table()
    listed = {f.name: (str(f.version), f.spec) for f in formats.FORMATS}
    assert set(table) == set(listed), "schemas/README.md's table and gtg_data/formats.py list different formats"
    for name, (version, spec) in listed.items():
        assert table[name][0] == version, f"{name}: schemas/README.md says {table[name][0]}, formats.py {version}"
        assert spec in table[name][1], f"{name}: specified in {spec} per formats.py, not in the README's row"
        assert (SCHEMAS / spec).is_file()


def test_formats_are_distinct():
    assert len({f.name for f in formats.FORMATS}) == len(formats.FORMATS)
    assert set(formats.FORMATS) == {v for v in vars(formats).values() if isinstance(v, formats.Format)}


def test_schema_documents_state_the_same_versions():
    store = formats.STORE
    assert re.match(rf"# gtg-data store format, version {re.escape(store.version)}\n",
                    (SCHEMAS / "store.md").read_text())
    meta = json.loads((SCHEMAS / "store_meta.schema.json").read_text())["properties"]
    assert re.fullmatch(meta["format_version"]["pattern"], store.version)
    assert meta["format"]["const"] == store.name
    objects = json.loads((SCHEMAS / "objects.schema.json").read_text())
    assert max(objects["properties"]["format_version"]["enum"]) == formats.OBJECTS.version
    assert f"(format_version {formats.OBJECTS.version})" in objects["title"]
    gripper = json.loads((SCHEMAS / "gripper.schema.json").read_text())
    assert max(gripper["properties"]["format_version"]["enum"]) == formats.GRIPPER.version
    for doc in sorted(SCHEMAS.glob("gtg_*.schema.json")):
        assert json.loads(doc.read_text())["x-gtg-schema-version"] == formats.SESSION.version, doc.name


def test_shipped_grippers_are_in_the_listed_gripper_format():
    import gtg_data
    from gtg_data.config import load_toml

    tomls = sorted((Path(gtg_data.__file__).parent / "grippers").glob("*.toml"))
    assert tomls
    for toml in tomls:
        assert load_toml(toml)["format_version"] == formats.GRIPPER.version, toml.name


def test_the_written_identifiers_are_the_listed_ones():
    """The values writers put into files come from formats.py (and are the ones existing files carry)."""
    from gtg_data.evaluation.runner import RESULT_FORMAT
    from gtg_data.model.checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_VERSION
    from gtg_data.store.format.layout import FORMAT_NAME, FORMAT_VERSION

    assert (FORMAT_NAME, FORMAT_VERSION) == ("gtg-data-store", "2.2")
    assert (CHECKPOINT_FORMAT, CHECKPOINT_VERSION) == ("gtg-data/gtgnet-checkpoint", 1)
    assert RESULT_FORMAT == "gtg-data-eval/1" and formats.SIM_SUMMARY.tag == "gtg-data-sim/1"
    assert formats.DECOMPOSITION_CACHE.tag == "gtg-sim-decomp/1"  # part of every cached part's key
