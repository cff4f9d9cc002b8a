import collections
import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest

from bishtorch.data.psb import PSBDataset, read_manifest
from bishtorch.io.mesh_files import MeshFormatError


@pytest.fixture(scope="module")
def psb(psb_root):
    return PSBDataset(psb_root)


@pytest.fixture(scope="module")
def all_meshes(psb):
    return psb.load(progress=False)


@pytest.fixture(scope="module")
def cup_folder_src(psb_root, tmp_path_factory):
    return _make_folder_copy(psb_root, tmp_path_factory.mktemp("psb_src"))


@pytest.fixture
def cup_folder(cup_folder_src, tmp_path):
    return Path(shutil.copytree(cup_folder_src, tmp_path / "psb"))


@pytest.mark.data
def test_reads_all_380_models_against_manifest(psb, all_meshes):
    meshes = all_meshes
    entries = {e.name: e for e in psb.entries}
    assert len(meshes) == 380 == len(entries)
    assert collections.Counter(m.category for m in meshes) == collections.Counter(
        e.category for e in entries.values())
    for m in meshes:
        e = entries[m.name]
        assert (len(m.vertices), len(m.faces)) == (e.n_vertices, e.n_faces)
        assert (m.face_labels >= 0).all()
        # label coverage: the face count of every label equals the manifest's
        counts = collections.Counter(m.label_names[i] for i in m.face_labels)
        assert dict(counts) == e.labels, m.name
    assert len(psb.categories) == 19


@pytest.mark.data
def test_label_ids_are_sorted_names_per_category(psb):
    assert psb.label_names("Cup") == ("body", "handle")
    assert psb.label_names("FourLeg") == ("earhorn", "head", "leg", "neck", "tail", "torso")
    with pytest.raises(KeyError, match="Nope"):
        psb.label_names("Nope")


def _make_folder_copy(psb_root, tmp_path, ids=(21, 22)):
    """Extract two Cup models into a folder laid out like the archive, with the manifest."""
    out = tmp_path / "psb"
    (out / "LabeledDB_new" / "Cup").mkdir(parents=True)
    names = {f"LabeledDB_new/Cup/{i}{s}" for i in ids for s in (".off", "_labels.txt")}
    with tarfile.open(psb_root / "LabeledDB_new.tar.xz") as tar:
        for member in tar:
            if member.name in names:
                (out / member.name).write_bytes(tar.extractfile(member).read())
    lines = (psb_root / "manifest.tsv").read_text().splitlines()
    keep = [lines[0]] + [ln for ln in lines[1:] if int(ln.split("\t")[0]) in ids]
    (out / "manifest.tsv").write_text("\n".join(keep) + "\n")
    return out


@pytest.mark.data
def test_folder_and_archive_agree(all_meshes, cup_folder):
    a = PSBDataset(cup_folder).load(categories=["Cup"])
    b = [m for m in all_meshes if m.name in ("Cup_21", "Cup_22")]
    assert [m.name for m in a] == [m.name for m in b] == ["Cup_21", "Cup_22"]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.vertices, y.vertices)
        np.testing.assert_array_equal(x.face_labels, y.face_labels)


@pytest.mark.data
def test_wrong_checksum_is_an_error(cup_folder):
    folder = cup_folder
    off = folder / "LabeledDB_new" / "Cup" / "21.off"
    off.write_bytes(off.read_bytes().replace(b"\n", b" \n", 1))
    with pytest.raises(MeshFormatError, match="21.off: wrong checksum"):
        PSBDataset(folder).load()
    PSBDataset(folder, verify=False).load()  # without verification the file still parses


@pytest.mark.data
def test_truncated_off_and_bad_labels(cup_folder):
    folder = cup_folder
    off = folder / "LabeledDB_new" / "Cup" / "21.off"
    original = off.read_bytes()
    off.write_bytes(b"\n".join(original.split(b"\n")[:100]))
    with pytest.raises(MeshFormatError, match="21.off: truncated"):
        PSBDataset(folder, verify=False).load()
    off.write_bytes(original)
    lab = folder / "LabeledDB_new" / "Cup" / "21_labels.txt"
    lab.write_text("body\n1 2 3\nhandle\n999999\n")
    with pytest.raises(MeshFormatError, match="21_labels.txt: label 'handle': face index outside"):
        PSBDataset(folder, verify=False).load()


def test_missing_root_names_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        PSBDataset(tmp_path / "nowhere")


def test_bad_manifest_line(tmp_path):
    p = tmp_path / "manifest.tsv"
    p.write_text("id\tcategory\tn_vertices\tn_faces\tn\tlabels\tsha\n1\tHuman\tx\n")
    with pytest.raises(MeshFormatError, match="manifest.tsv: line 2"):
        read_manifest(p)
