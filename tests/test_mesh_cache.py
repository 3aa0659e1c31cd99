"""The cache of simplified robot meshes: where it lives, hits, and when it must rebuild."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import trimesh

import planner.mesh_cache as mesh_cache
from planner.mesh_cache import CACHE_DIR_ENV, cache_dir, cached_visual_parts
from planner.robot_meshes import robot_visual_parts
from robots import load_robot


def test_the_suite_keeps_the_cache_in_a_temporary_folder():
    from conftest import CACHE_DIR_ENV as SUITE_ENV

    assert SUITE_ENV == CACHE_DIR_ENV
    assert cache_dir() != Path.home() / ".cache" / "stanceplan"


def test_cache_dir_follows_the_override_then_xdg_then_home(monkeypatch, tmp_path):
    monkeypatch.setenv(CACHE_DIR_ENV, str(tmp_path / "mine"))
    monkeypatch.setenv("XDG_CACHE_HOME", "/xdg")
    assert cache_dir() == tmp_path / "mine"
    monkeypatch.delenv(CACHE_DIR_ENV)
    assert cache_dir() == Path("/xdg/stanceplan")
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")  # XDG: relative paths are invalid
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "stanceplan"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_dir() == tmp_path / "home" / ".cache" / "stanceplan"


class _MeshRobot:
    """A robot-like object (name, URDF file, model, visual model) with one STL mesh part and one
    box, on solo12's kinematic model; its files live in ``folder``."""

    def __init__(self, folder: Path, solo):
        self.name = "meshbot"
        self.model = solo.model
        self.urdf_path = folder / "meshbot.urdf"
        if not self.urdf_path.exists():
            self.urdf_path.write_text("<robot name='meshbot'/>")
        self.stl = folder / "ball.stl"
        if not self.stl.exists():
            trimesh.creation.icosphere(subdivisions=5, radius=0.04).export(self.stl)  # 20480 f
        self.builds = 0
        self.knee = solo.model.getJointId("FL_KFE")

    @property
    def visual_model(self) -> pin.GeometryModel:
        import coal

        self.builds += 1
        gm = pin.GeometryModel()
        knee = self.knee
        placement = pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.2, 0.3), np.array([0.0, 0.01, -0.1]))
        gm.addGeometryObject(
            pin.GeometryObject("ball", knee, 0, placement, coal.BVHModelOBBRSS(), str(self.stl),
                               np.ones(3), True, np.array([0.2, 0.4, 0.6, 1.0]))
        )  # fmt: skip
        gm.addGeometryObject(
            pin.GeometryObject("plate", 1, 0, pin.SE3.Identity(), coal.Box(0.1, 0.2, 0.02))
        )
        return gm


@pytest.fixture
def solo():
    return load_robot("solo12")


def _same_parts(a, b) -> None:
    assert [p.name for p in a] == [p.name for p in b]
    for x, y in zip(a, b, strict=True):
        assert (x.parent_joint, x.shape, x.dims, x.color, x.source) == (
            y.parent_joint, y.shape, y.dims, y.color, y.source
        )  # fmt: skip
        assert x.opacity == pytest.approx(y.opacity) and x.source_faces == y.source_faces
        assert np.array_equal(x.placement_in_joint, y.placement_in_joint)
        assert np.array_equal(x.vertices, y.vertices) and np.array_equal(x.faces, y.faces)


def test_second_call_is_a_hit_that_builds_no_visual_model(tmp_path, monkeypatch, solo):
    monkeypatch.setenv(CACHE_DIR_ENV, str(tmp_path / "cache"))
    robot = _MeshRobot(tmp_path, solo)
    first = cached_visual_parts(robot, face_budget=600)
    assert not first.hit and first.path.is_file() and robot.builds >= 1
    assert first.path.parent == tmp_path / "cache" / "meshes"
    direct = robot_visual_parts(robot.visual_model, robot.model, face_budget=600)
    _same_parts(first.parts, direct)
    builds = robot.builds
    second = cached_visual_parts(robot, face_budget=600)
    assert second.hit and robot.builds == builds  # no visual model, no simplification
    _same_parts(second.parts, first.parts)
    assert not second.parts[0].vertices.flags.writeable
    # another face budget is another entry
    other = cached_visual_parts(robot, face_budget=900)
    assert not other.hit and other.path != first.path


def test_changed_files_rebuild(tmp_path, monkeypatch, solo):
    monkeypatch.setenv(CACHE_DIR_ENV, str(tmp_path / "cache"))
    robot = _MeshRobot(tmp_path, solo)
    entry = cached_visual_parts(robot, face_budget=600).path
    st = robot.stl.stat()
    os.utime(robot.stl, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a mesh file edited
    again = cached_visual_parts(robot, face_budget=600)
    assert not again.hit and again.path == entry
    assert cached_visual_parts(robot, face_budget=600).hit  # rewritten with the new stamp
    robot.urdf_path.write_text("<robot name='meshbot'><!-- edited --></robot>")
    edited = cached_visual_parts(robot, face_budget=600)
    assert not edited.hit and edited.path != entry  # another URDF checksum, another entry


def test_joint_renamed_in_the_model_rebuilds(tmp_path, monkeypatch, solo):
    monkeypatch.setenv(CACHE_DIR_ENV, str(tmp_path / "cache"))
    robot = _MeshRobot(tmp_path, solo)
    cached_visual_parts(robot, face_budget=600)
    model = pin.Model(solo.model)
    model.names[model.getJointId("FL_KFE")] = "renamed_knee"
    robot.model = model
    assert not cached_visual_parts(robot, face_budget=600).hit


def test_corrupt_entry_is_rebuilt_and_unwritable_cache_is_skipped(
    tmp_path, monkeypatch, solo, caplog
):
    monkeypatch.setenv(CACHE_DIR_ENV, str(tmp_path / "cache"))
    robot = _MeshRobot(tmp_path, solo)
    entry = cached_visual_parts(robot, face_budget=600).path
    entry.write_bytes(b"not an npz file")
    with caplog.at_level(logging.WARNING, logger="planner.mesh_cache"):
        again = cached_visual_parts(robot, face_budget=600)
    assert not again.hit and any("unreadable" in r.message for r in caplog.records)
    assert cached_visual_parts(robot, face_budget=600).hit
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    monkeypatch.setenv(CACHE_DIR_ENV, str(blocker))  # a file: no cache folder can be made
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="planner.mesh_cache"):
        parts = cached_visual_parts(robot, face_budget=600)
    assert not parts.hit and len(parts.parts) == 2
    assert any("cannot cache" in r.message for r in caplog.records)


def test_catalog_robot_hit_matches_a_fresh_simplification(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_DIR_ENV, str(tmp_path / "cache"))
    robot = load_robot("solo12")
    first = cached_visual_parts(robot)
    fresh = load_robot("solo12")

    def no_visual_model(self):
        raise AssertionError("a cache hit must not build the visual model")

    monkeypatch.setattr(type(fresh), "visual_model", property(no_visual_model))
    hit = cached_visual_parts(fresh)
    assert hit.hit
    _same_parts(hit.parts, first.parts)
    assert mesh_cache.cache_dir() == tmp_path / "cache"
