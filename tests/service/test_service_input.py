"""What the service refuses, and how: decompression bombs, ids, non-finite and coerced values, the inputs that were
500s, and the two request paths of the hot routes (fast lane and FastAPI) answering every body alike.

Every refusal is a typed 4xx, ``{"error": {"code", "message", "field"}}``, that names what was wrong, and leaves
nothing written.
"""

from __future__ import annotations

import io
import json
import struct
import threading
import warnings
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any
from urllib.parse import quote

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

import sim
from service.app import create_app
from service.config import Settings
from service.schemas.costmap import CostmapInfo

KEY = "k3y-k3y-k3y-k3y-k3y"
W = {"X-API-Key": KEY}
DEFAULT = "prisoner_escape-default"
PLAN = {"domain": "prisoner_escape", "start": [2300, 2200], "hideouts": [[323, 1623], [376, 1190]], "seed": 0}
NPY = {**W, "content-type": "application/x-npy"}
PNG = {**W, "content-type": "image/png"}
JSON = {**W, "content-type": "application/json"}
BIG = "9" * 400  # a JSON integer no float holds
DEEP = b"[" * 100_000 + b"]" * 100_000


@dataclass
class Lanes:
    fast: TestClient  # DRP_FAST_LANE=true: the hot routes answered ahead of FastAPI
    slow: TestClient  # DRP_FAST_LANE=false: the same routes through FastAPI's stack
    eid: str  # one prisoner episode, the same id and state in both apps
    narco_eid: str  # a Narco episode in the fast-lane app
    obs: list[float]  # an observation of the prisoner episode

    @property
    def both(self) -> tuple[TestClient, TestClient]:
        return self.fast, self.slow


def _path_from(domain: str, seed: int) -> tuple[list[float], list[list[float]]]:
    obs, info = sim.make(domain).reset(seed=seed)
    p = info["evader_position"]
    return obs.tolist(), np.stack([np.linspace(p[0], p[0] + 90, 10), np.linspace(p[1], p[1] + 90, 10)],
                                  axis=1).round().tolist()


@pytest.fixture(scope="module")
def lanes(tmp_path_factory) -> Iterator[Lanes]:
    def app(fast: bool) -> TestClient:
        return TestClient(create_app(Settings(data_dir=tmp_path_factory.mktemp(f"fast{fast}"), fast_lane=fast,
                                              api_key=KEY, max_body_bytes=600_000)))

    with app(True) as fast, app(False) as slow:
        obs, path = _path_from("prisoner_escape", 9)
        r = fast.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path, "seed": 3}, headers=W)
        assert r.status_code == 201, r.text
        eid = r.json()["episode_id"]
        twin = fast.app.state.services.store.get_episode(eid)
        slow.app.state.services.store.put_episode(twin)  # the same episode in both: same answers
        zoned = fast.put(f"/v1/costmaps/{ZONED}?domain=prisoner_escape", content=_npy(np.zeros((243, 243))),
                         headers=NPY)
        assert zoned.status_code == 201, zoned.text
        _, npath = _path_from("narco_interdiction", 1)
        r = fast.post("/v1/episodes", json={"domain": "narco_interdiction", "waypoints": npath}, headers=W)
        assert r.status_code == 201, r.text
        yield Lanes(fast, slow, eid, r.json()["episode_id"], obs)


def assert_error(r: Any, status: int, code: str | None, field: str | None) -> dict[str, Any]:
    """The typed error, checked: status, code and the field it names (a prefix: 'observation' for
    'observation.3')."""
    assert r.status_code == status, (r.status_code, r.text[:300])
    err = r.json()["error"]
    assert set(err) == {"code", "message", "field"} and err["message"]
    if code is not None:
        assert err["code"] == code, err
    if field is None:
        assert err["field"] is None, err
    else:
        assert err["field"] is not None and (err["field"] == field or err["field"].startswith(field + ".")), err
    return err


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=arr.dtype.hasobject)
    return buf.getvalue()


def _npy_header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    """A version 1.0 .npy header as numpy writes it, for a shape whose data does not follow."""
    header = repr({"descr": descr, "fortran_order": False, "shape": shape}).encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header


def _png_zeros(width: int, height: int) -> bytes:
    """A valid 8-bit grey PNG of zeros, built by hand: a few KB that inflate to width x height bytes."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    rows = zlib.compress(b"".join(b"\x00" + bytes(width) for _ in range(height)), 9)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", rows) + chunk(b"IEND", b""))


def _grid_put(c: TestClient, cid: str, body: bytes, headers: dict[str, str], query: str = "") -> Any:
    return c.put(f"/v1/costmaps/{cid}?domain=prisoner_escape{query}", content=body, headers=headers)


# ---------------------------------------------------------------------------------------------- item 2: bombs
def test_png_past_the_cell_limit_is_refused_from_its_header_without_decoding(lanes: Lanes, monkeypatch) -> None:
    decoded: list[int] = []
    real = cv2.imdecode
    monkeypatch.setattr(cv2, "imdecode", lambda *a: decoded.append(1) or real(*a))
    bomb = _png_zeros(2000, 2000)  # 4,000,000 cells against the default limit of 1,000,000
    assert len(bomb) < 10_000
    err = assert_error(_grid_put(lanes.fast, "bomb", bomb, PNG), 422, "grid_too_large", "grid")
    assert decoded == [] and "2000 x 2000" in err["message"]
    assert lanes.fast.get("/v1/costmaps/bomb").status_code == 404
    # the same header check lets a grid within the limit through, decoded once
    ok = _grid_put(lanes.fast, "small-png", _png_zeros(243, 243), PNG)
    assert ok.status_code == 201 and ok.json()["rows"] == 243 and decoded == [1]


def test_npy_header_claiming_a_huge_shape_is_refused_before_loading(lanes: Lanes) -> None:
    err = assert_error(_grid_put(lanes.fast, "bomb", _npy_header((1_000_000, 100_000)) + bytes(64), NPY), 422,
                       "grid_too_large", "grid")
    assert "100000000000 cells" in err["message"]


@pytest.mark.parametrize(("name", "body", "code", "field"), [
    ("strings", _npy(np.full((4, 4), "ab")), "bad_grid", "grid"),
    ("structured", _npy(np.zeros((4, 4), dtype=[("a", "f8"), ("b", "i4")])), "bad_grid", "grid"),
    ("void V8", _npy(np.zeros((4, 4), dtype="V8")), "bad_grid", "grid"),
    ("complex", _npy(np.zeros((4, 4), complex)), "bad_grid", "grid"),
    ("object", _npy(np.full((4, 4), None, dtype=object)), "bad_grid", "grid"),
    ("datetime", _npy(np.zeros((4, 4), dtype="datetime64[s]")), "bad_grid", "grid"),
    ("3-D", _npy(np.zeros((2, 243, 243), np.uint8)), "bad_grid", "grid"),
    ("truncated data", _npy(np.zeros((243, 243)))[:-100], "bad_grid", "body"),
    ("header only", _npy_header((243, 243)), "bad_grid", "body"),
    ("empty body", b"", "bad_grid", "body"),
    ("not an array", b"not an array", "bad_grid", "body"),
])
def test_npy_bodies_that_are_not_plain_number_grids_are_refused(lanes: Lanes, name: str, body: bytes, code: str,
                                                                field: str) -> None:
    assert_error(_grid_put(lanes.fast, "npy-bad", body, NPY), 422, code, field)
    assert lanes.fast.get("/v1/costmaps/npy-bad").status_code == 404


def test_npz_archives_are_refused(lanes: Lanes) -> None:
    buf = io.BytesIO()
    np.savez(buf, grid=np.zeros((243, 243)))
    assert_error(_grid_put(lanes.fast, "npz", buf.getvalue(), NPY), 422, "bad_grid", "body")


@pytest.mark.parametrize("dtype", [bool, np.uint8, np.int64, np.float16, np.float32, ">f8"])
def test_npy_grids_of_plain_numbers_are_accepted(lanes: Lanes, dtype: Any) -> None:
    grid = np.zeros((243, 243), dtype=dtype)
    r = _grid_put(lanes.fast, f"npy-ok-{np.dtype(dtype).name}", _npy(grid), NPY)  # a new costmap each
    assert r.status_code == 201 and (r.json()["rows"], r.json()["cols"]) == (243, 243)


def test_grid_decoding_leaves_the_event_loop_free(lanes: Lanes, monkeypatch) -> None:
    """While an upload is decoded, /healthz answers: the decoder is held until the health check came back, which
    can only happen if the decoder does not hold the event loop."""
    import service.costmaps as costmaps

    real = costmaps.decode_grid
    started, healthz_answered = threading.Event(), threading.Event()
    seen: dict[str, Any] = {}

    def held_decode(*args: Any) -> Any:
        started.set()
        seen["healthz answered while decoding"] = healthz_answered.wait(timeout=10)
        return real(*args)

    monkeypatch.setattr(costmaps, "decode_grid", held_decode)
    upload = threading.Thread(target=lambda: seen.update(put=_grid_put(lanes.fast, "held", _npy(np.zeros((243, 243))),
                                                                       NPY)))
    upload.start()
    assert started.wait(timeout=60)
    assert lanes.fast.get("/healthz").status_code == 200
    healthz_answered.set()
    upload.join(timeout=60)
    assert seen["healthz answered while decoding"] is True
    assert seen["put"].status_code == 201


# ----------------------------------------------------------------------------------------------- item 6: ids
BAD_IDS = ["prisoner_escape-def\u0430ult", "\uff21\uff22", "\u0663\u0664", "a" * 65, "new\nline", "sp ace",
           "\u00e9t\u00e9"]


@pytest.mark.parametrize("cid", BAD_IDS)
def test_costmap_ids_outside_ascii_are_refused_before_any_write(lanes: Lanes, cid: str) -> None:
    c, store = lanes.fast, lanes.fast.app.state.services.store
    zone = {"shape": "circle", "center": [900, 900], "radius": 10}
    q = quote(cid, safe="")  # as a client sends it: percent-encoded UTF-8
    assert_error(_grid_put(c, q, _npy(np.zeros((243, 243))), NPY), 422, "bad_id", "costmap_id")
    assert_error(c.post(f"/v1/costmaps/{q}/zones", json=zone, headers=W), 422, "bad_id", "costmap_id")
    assert_error(c.put(f"/v1/costmaps/{q}/zones", json={"zones": [zone]}, headers=W), 422, "bad_id", "costmap_id")
    assert_error(c.delete(f"/v1/costmaps/{q}/zones/z", headers=W), 422, "bad_id", "costmap_id")
    assert_error(c.get(f"/v1/costmaps/{q}"), 422, "bad_id", "costmap_id")
    assert_error(c.get(f"/v1/costmaps/{q}/image.png"), 422, "bad_id", "costmap_id")
    for lane in lanes.both:
        assert_error(lane.post("/v1/plan", json={**PLAN, "costmap_id": cid}, headers=W), 422, None, "costmap_id")
    assert store.get_costmap(cid) is None
    assert cid not in [m["id"] for m in c.get("/v1/costmaps").json()]


def test_ascii_ids_with_dots_dashes_and_underscores_are_accepted(lanes: Lanes) -> None:
    cid = "Team_7.north-" + "x" * 51  # 64 characters
    r = _grid_put(lanes.fast, cid, _npy(np.zeros((243, 243))), NPY)
    assert r.status_code == 201 and r.headers["ETag"] == f'"{cid}-v1"'
    assert lanes.fast.get(f"/v1/costmaps/{cid}").status_code == 200


# ------------------------------------------------------------------------------------- item 7: finite, on map
ZONED = "zoned"  # a costmap of the fast-lane app only: the default costmaps of the two apps stay alike
ZONES = f"/v1/costmaps/{ZONED}/zones"


@pytest.mark.parametrize(("raw", "field"), [
    (b'{"shape":"circle","center":[900,900],"radius":Infinity}', "radius"),
    (b'{"shape":"circle","center":[900,900],"radius":1e999}', "radius"),
    (b'{"shape":"circle","center":[NaN,900],"radius":5}', "center"),
    (b'{"shape":"circle","center":[900,900],"radius":5,"cost":NaN}', "cost"),
    (b'{"shape":"polygon","points":[[1,1],[-Infinity,5],[9,9]]}', "points"),
])
def test_non_finite_zone_numbers_are_refused(lanes: Lanes, raw: bytes, field: str) -> None:
    before = lanes.fast.get(f"/v1/costmaps/{ZONED}").json()["version"]
    assert_error(lanes.fast.post(ZONES, content=raw, headers=JSON), 422, "invalid_request", field)
    assert lanes.fast.get(f"/v1/costmaps/{ZONED}").json()["version"] == before
    listed = lanes.fast.get("/v1/costmaps")  # what the client's costmaps() reads back (it raised on a null radius)
    assert listed.status_code == 200 and [CostmapInfo.model_validate(m) for m in listed.json()]


@pytest.mark.parametrize(("path", "raw", "field"), [
    ("/v1/plan", b'{"domain":"prisoner_escape","start":[NaN,1],"hideouts":[[323,1623]]}', "start"),
    ("/v1/plan", b'{"domain":"prisoner_escape","start":[2300,2200],"hideouts":[[323,1e999]]}', "hideouts.0"),
    ("/v1/episodes", b'{"domain":"prisoner_escape","waypoints":[[1,Infinity]]}', "waypoints.0"),
    ("/v1/policy/act", b'{"domain":"prisoner_escape","observations":[[NaN]]}', "observations.0.0"),
])
def test_non_finite_numbers_are_refused_everywhere(lanes: Lanes, path: str, raw: bytes, field: str) -> None:
    for c in lanes.both:
        assert_error(c.post(path, content=raw, headers=JSON), 422, "invalid_request", field)


def test_non_finite_step_observation_is_refused(lanes: Lanes) -> None:
    raw = json.dumps({"observation": [float("inf"), *lanes.obs[1:]]}).encode()
    for c in lanes.both:
        assert_error(c.post(f"/v1/episodes/{lanes.eid}/step", content=raw, headers=JSON), 422, "invalid_request",
                     "observation.0")


def test_grid_resolution_must_be_finite(lanes: Lanes) -> None:
    for res in ("inf", "nan", "-inf"):
        assert_error(_grid_put(lanes.fast, "res", _npy(np.zeros((243, 243))), NPY, f"&resolution={res}"), 422,
                     "invalid_request", "resolution")


@pytest.mark.parametrize(("zone", "code", "field"), [
    ({"shape": "circle", "center": [-5000, 99999], "radius": 10}, "off_map", "zone.center"),
    ({"shape": "circle", "center": [2429, 5], "radius": 10}, "off_map", "zone.center"),
    ({"shape": "polygon", "points": [[10, 10], [20, 10], [15, -0.5]]}, "off_map", "zone.points.2"),
    ({"shape": "polygon", "points": [[-5000, 0], [-4000, 0], [-4500, -900]]}, "off_map", "zone.points.0"),
    ({"shape": "circle", "center": [900, 900], "radius": 10, "expires_at": "2030-01-01T00:00:00"}, "no_time_zone",
     "zone.expires_at"),
    ({"shape": "circle", "center": [900, 900], "radius": 10, "expires_at": "2001-01-01T00:00:00Z"},
     "already_expired", "zone.expires_at"),
])
def test_zones_off_the_map_or_with_a_bad_expiry_are_refused(lanes: Lanes, zone: dict, code: str,
                                                            field: str) -> None:
    before = lanes.fast.get(f"/v1/costmaps/{ZONED}").json()["version"]
    assert_error(lanes.fast.post(ZONES, json=zone, headers=W), 422, code, field)
    listed = {**zone, "id": "listed"}
    assert_error(lanes.fast.put(ZONES, json={"zones": [listed]}, headers=W), 422, code,
                 field.replace("zone", "zones.0"))
    assert lanes.fast.get(f"/v1/costmaps/{ZONED}").json()["version"] == before


def test_zones_on_the_map_edge_with_a_future_aware_expiry_are_accepted(lanes: Lanes) -> None:
    soon = (datetime.now(UTC) + timedelta(hours=1)).isoformat()
    zones = [{"id": "edge", "shape": "polygon", "points": [[0, 0], [2428, 0], [2428, 2428]], "cost": 0.2},
             {"id": "soon", "shape": "circle", "center": [900, 900], "radius": 10, "expires_at": soon},
             {"id": "offset", "shape": "circle", "center": [900, 900], "radius": 10,
              "expires_at": "2100-01-01T00:00:00+05:30"}]
    r = lanes.fast.put(ZONES, json={"zones": zones}, headers=W)
    assert r.status_code == 200 and [z["active"] for z in r.json()["zones"]] == [True, True, True]
    assert lanes.fast.put(ZONES, json={"zones": []}, headers=W).status_code == 200


# ----------------------------------------------------------------------------------- item 8: what were 500s
def test_a_huge_integer_in_a_step_observation_is_a_422(lanes: Lanes) -> None:
    raw = json.dumps({"observation": lanes.obs}).replace(json.dumps(lanes.obs[0]), BIG, 1).encode()
    for c in lanes.both:
        assert_error(c.post(f"/v1/episodes/{lanes.eid}/step", content=raw, headers=JSON), 422, "invalid_request",
                     "observation.0")


@pytest.mark.parametrize("path", ["/v1/plan", "/v1/episodes/{eid}/step", ZONES, "/v1/episodes", "/v1/policy/act"])
@pytest.mark.parametrize("wrap", [b"%s", b'{"observation":%s}', b'{"zones":%s}'])
def test_deeply_nested_json_is_a_422(lanes: Lanes, path: str, wrap: bytes) -> None:
    body = wrap.replace(b"%s", DEEP)
    for c in lanes.both:
        err = assert_error(c.post(path.format(eid=lanes.eid), content=body, headers=JSON), 422, "invalid_request", None)
        assert "not valid JSON" in err["message"]


def test_zone_list_put_with_deep_nesting_is_a_422(lanes: Lanes) -> None:
    assert_error(lanes.fast.put(ZONES, content=b'{"zones":' + DEEP + b"}", headers=JSON), 422, "invalid_request", None)


def test_narco_step_and_act_with_values_of_1e308_are_422(lanes: Lanes) -> None:
    size = lanes.fast.app.state.services.served.domains["narco_interdiction"].reader.size
    steps = lanes.fast.get(f"/v1/episodes/{lanes.narco_eid}").json()["steps"]
    for c in lanes.both:  # the step's episode lives in the fast app; the slow app answers 422 before looking it up
        step = c.post(f"/v1/episodes/{lanes.narco_eid}/step", json={"observation": [1e308] * size}, headers=W)
        assert_error(step, 422, "invalid_request", "observation.0")
    r = lanes.fast.post("/v1/policy/act", json={"domain": "narco_interdiction", "observations": [[1e308] * (size + 2)]},
                        headers=W)
    assert_error(r, 422, "invalid_request", "observations.0.0")
    assert lanes.fast.get(f"/v1/episodes/{lanes.narco_eid}").json()["steps"] == steps


def test_observations_inside_the_observation_space_still_step(lanes: Lanes) -> None:
    size = lanes.fast.app.state.services.served.domains["narco_interdiction"].reader.size
    r = lanes.fast.post(f"/v1/episodes/{lanes.narco_eid}/step", json={"observation": [1] * 2 + [-1.0] * (size - 2)},
                        headers=W)
    assert r.status_code == 200 and r.json()["step"] >= 1


@pytest.mark.parametrize(("change", "field"), [
    ({"seeds": [2**64], "steps": [0]}, "seeds.0"), ({"seeds": [0], "steps": [2**64]}, "steps.0"),
    ({"seeds": [2**53], "steps": [0]}, "seeds.0"), ({"seeds": [-1], "steps": [0]}, "seeds.0"),
])
def test_act_seeds_and_steps_past_the_json_safe_range_are_422(lanes: Lanes, change: dict, field: str) -> None:
    full = sim.make_vec("prisoner_escape", num_envs=1, reward="piece").reset(seed=3)[0].tolist()
    r = lanes.fast.post("/v1/policy/act", json={"domain": "prisoner_escape", "observations": full, **change},
                        headers=W)
    assert_error(r, 422, "invalid_request", field)
    ok = lanes.fast.post("/v1/policy/act", json={"domain": "prisoner_escape", "observations": full,
                                                 "seeds": [2**53 - 1], "steps": [2**53 - 1]}, headers=W)
    assert ok.status_code == 200


@pytest.mark.parametrize(("body", "headers", "field"), [
    (b"", PNG, "body"), (b"", NPY, "body"), (b"", JSON, "body"),
    (("[" + ",".join(["[" + ",".join([BIG] * 25) + "]"] * 25) + "]").encode(), JSON, "grid.0.0"),
    (json.dumps({"grid": [[0.1] * 25] * 24 + [[0.1] * 24]}).encode(), JSON, "grid"),
    (json.dumps({"grid": []}).encode(), JSON, "grid"), (json.dumps([[]]).encode(), JSON, "grid"),
    (json.dumps({"rows": [[0.1]]}).encode(), JSON, "grid"), (b'"grid"', JSON, "grid"),
])
def test_empty_and_malformed_grid_bodies_are_422(lanes: Lanes, body: bytes, headers: dict, field: str) -> None:
    assert_error(_grid_put(lanes.fast, "g-bad", body, headers, "&resolution=100"), 422, "bad_grid", field)
    assert lanes.fast.get("/v1/costmaps/g-bad").status_code == 404


# ----------------------------------------------------------------------------------------- item 9: no coercion
@pytest.mark.parametrize(("grid", "field"), [
    ([["0.5"] * 25] * 25, "grid.0.0"), ([[True] * 25] * 25, "grid.0.0"), ({"grid": [[0.1] * 24 + [None]] * 25},
                                                                           "grid.0.24"),
    ({"grid": [[0.1] * 25] * 24 + [[0.1] * 24 + [[0.1]]]}, "grid.24.24"),
])
def test_json_grids_of_anything_but_numbers_are_refused(lanes: Lanes, grid: Any, field: str) -> None:
    r = lanes.fast.put("/v1/costmaps/g-coerce?domain=prisoner_escape&resolution=100", json=grid, headers=W)
    assert_error(r, 422, "bad_grid", field)


def test_json_grids_of_ints_and_floats_are_accepted(lanes: Lanes) -> None:
    r = lanes.fast.put("/v1/costmaps/g-ints?domain=prisoner_escape&resolution=100",
                       json={"grid": [[0, 1] * 12 + [0.5]] * 25}, headers=W)
    assert r.status_code == 201 and r.json()["cols"] == 25


@pytest.mark.parametrize("ext", [".jpg", ".bmp", ".tiff", ".webp"])
def test_other_image_formats_sent_as_png_are_refused(lanes: Lanes, ext: str) -> None:
    img = (np.random.default_rng(0).random((243, 243)) * 255).astype(np.uint8)
    err = assert_error(_grid_put(lanes.fast, "img", cv2.imencode(ext, img)[1].tobytes(), PNG), 422, "bad_grid", "body")
    assert "PNG signature" in err["message"]


@pytest.mark.parametrize(("change", "field"), [
    ({"start": [True, False]}, "start.0"), ({"num_samples": "5"}, "num_samples"), ({"num_samples": 5.0},
                                                                                    "num_samples"),
    ({"return_candidates": "yes"}, "return_candidates"), ({"return_candidates": 1}, "return_candidates"),
    ({"seed": "0"}, "seed"), ({"seed": True}, "seed"), ({"hideouts": [["323", 1623]]}, "hideouts.0.0"),
    ({"start": [2300, 2200, 1]}, "start"),
])
def test_plan_fields_are_not_coerced(lanes: Lanes, change: dict, field: str) -> None:
    for c in lanes.both:
        assert_error(c.post("/v1/plan", json={**PLAN, **change}, headers=W), 422, "invalid_request", field)


@pytest.mark.parametrize(("path", "body", "field"), [
    (ZONES, {"shape": "circle", "center": [900, 900], "radius": 10, "impassable": "yes"}, "impassable"),
    (ZONES, {"shape": "circle", "center": [900, 900], "radius": "10"}, "radius"),
    (ZONES, {"shape": "circle", "center": [900, True], "radius": 10}, "center.1"),
    (ZONES, {"shape": "circle", "center": [900, 900], "radius": 10, "expires_at": 4102444800}, "expires_at"),
    (ZONES, {"shape": "circle", "center": [900, 900], "radius": 10, "expires_at": True}, "expires_at"),
    ("/v1/episodes", {"domain": "prisoner_escape", "waypoints": [[1, 2]] * 10, "deterministic": "yes"},
     "deterministic"),
    ("/v1/episodes", {"domain": "prisoner_escape", "waypoints": [[1, 2]] * 10, "seed": "5"}, "seed"),
    ("/v1/policy/act", {"domain": "prisoner_escape", "observations": [["0.1"] * 27]}, "observations.0.0"),
    ("/v1/policy/act", {"domain": "prisoner_escape", "observations": [[0.1] * 27], "seeds": [True], "steps": [0]},
     "seeds.0"),
])
def test_other_write_fields_are_not_coerced(lanes: Lanes, path: str, body: dict, field: str) -> None:
    assert_error(lanes.fast.post(path, json=body, headers=W), 422, "invalid_request", field)


def test_int_coordinates_and_observation_entries_are_still_numbers(lanes: Lanes) -> None:
    for c in lanes.both:
        r = c.post("/v1/plan", json={**PLAN, "num_samples": 5}, headers=W)
        assert r.status_code == 200 and r.json()["best"]["waypoints"][0] == [2300.0, 2200.0]


@pytest.mark.parametrize("observation", [["0.1"] * 25, [True] * 25, [0.1] * 24 + [None], [[0.1]] * 25])
def test_step_observations_are_not_coerced(lanes: Lanes, observation: list) -> None:
    for c in lanes.both:
        assert_error(c.post(f"/v1/episodes/{lanes.eid}/step", json={"observation": observation}, headers=W), 422,
                     "invalid_request", "observation")


# ----------------------------------------------------------------------- item 13: one validation, both lanes
def test_duplicate_api_key_headers_are_refused_on_every_write(lanes: Lanes) -> None:
    for pair in ([KEY, "wrong"], ["wrong", KEY], [KEY, KEY]):
        headers = [("X-API-Key", v) for v in pair]
        for c in lanes.both:
            assert_error(c.post("/v1/plan", json=PLAN, headers=headers), 400, "api_key_repeated", "X-API-Key")
            step = c.post(f"/v1/episodes/{lanes.eid}/step", json={"observation": lanes.obs}, headers=headers)
            assert_error(step, 400, "api_key_repeated", "X-API-Key")
        zone = lanes.fast.post(ZONES, json={"shape": "circle", "center": [9, 9], "radius": 1}, headers=headers)
        assert_error(zone, 400, "api_key_repeated", "X-API-Key")


@pytest.mark.parametrize("ctype", ["text/plain", "application/x-www-form-urlencoded", "image/png"])
def test_hot_routes_refuse_bodies_that_are_not_declared_json(lanes: Lanes, ctype: str) -> None:
    raw = json.dumps({"observation": lanes.obs}).encode()
    for c in lanes.both:
        assert_error(c.post(f"/v1/episodes/{lanes.eid}/step", content=raw, headers={**W, "content-type": ctype}), 422,
                     "bad_content_type", "Content-Type")
        assert_error(c.post("/v1/plan", content=json.dumps(PLAN).encode(), headers={**W, "content-type": ctype}), 422,
                     "bad_content_type", "Content-Type")


def _bodies() -> st.SearchStrategy[bytes]:
    """Request bodies from well formed to hostile: step and plan bodies, valid or with odd entries (strings, bools,
    huge ints, NaN, lists), JSON values of any shape, raw bytes, deep nesting, and bodies past the 600,000-byte
    limit. Each kind is drawn about equally often."""
    scalars = (st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=4)
               | st.just(10**400) | st.just(2**64))
    anything = st.recursive(scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=4), c,
                                                                                            max_size=4),
                            max_leaves=12)
    entry = st.floats(-1, 1) | st.integers(-1, 1) | scalars | st.lists(st.floats(-1, 1), max_size=2)
    obs_ok = st.lists(st.floats(-1, 1, width=32), min_size=25, max_size=25)
    step = st.fixed_dictionaries({"observation": obs_ok | st.lists(entry, min_size=23, max_size=27) | anything},
                                 optional={"extra": anything})
    optional = {"num_samples": st.integers(1, 8) | st.integers(-1, 300) | anything,
                "return_candidates": st.booleans() | anything,
                "costmap_id": st.sampled_from([DEFAULT, "nope", "\uff21\uff22", "x" * 65]) | anything,
                "seed": st.integers(0, 2**53 - 1) | st.integers(-1, 2**64) | anything}
    plan_ok = st.fixed_dictionaries({"domain": st.just("prisoner_escape"), "start": st.just([2300, 2200]),
                                     "hideouts": st.just([[323, 1623]])}, optional=optional)
    plan_odd = st.fixed_dictionaries({}, optional={
        "domain": st.sampled_from(["prisoner_escape", "mars"]) | anything,
        "start": st.just([2300, 2200]) | st.lists(entry, max_size=3) | anything,
        "hideouts": st.just([[323, 1623]]) | st.lists(st.lists(entry, max_size=3), max_size=2) | anything,
        **optional})
    dumps = lambda v: json.dumps(v, allow_nan=True).encode()  # noqa: E731  (NaN and Infinity tokens included)
    deep = st.integers(1, 100_000).map(lambda n: b'{"observation":' + b"[" * n + b"]" * n + b"}")
    too_big = st.integers(600_001, 700_000).map(lambda n: b" " * n)
    return st.one_of(step.map(dumps), plan_ok.map(dumps), plan_odd.map(dumps), anything.map(dumps),
                     st.binary(max_size=40), deep, too_big)


@st.composite
def _requests(draw: st.DrawFn) -> dict[str, Any]:
    """A body, its Content-Type and X-API-Key headers (the right key about half the time), and its route."""
    keys = draw(st.just([KEY]) | st.sampled_from([[], ["wrong"], [KEY, KEY], [KEY, "wrong"], ["wrong", KEY],
                                                   [b"\xff\xfe"]]))
    ctype = draw(st.sampled_from([None, "application/json", "application/json; charset=utf-8"])
                 | st.sampled_from(["text/plain", "application/x-www-form-urlencoded", "application/problem+json",
                                    "", "multipart/form-data; boundary=x"]))
    headers: list[tuple[str, str | bytes]] = [("X-API-Key", k) for k in keys]
    if ctype is not None:
        headers.append(("Content-Type", ctype))
    path = draw(st.sampled_from(["step", "step-unknown", "plan"]))
    return {"path": path, "body": draw(_bodies()), "headers": headers, "streamed": draw(st.booleans())}


@settings(max_examples=200, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(req=_requests())
@example(req={"path": "plan", "body": json.dumps({**PLAN, "return_candidates": True}).encode(), "streamed": False,
              "headers": [("X-API-Key", KEY), ("Content-Type", "application/json")]})
@example(req={"path": "plan", "body": json.dumps(PLAN).encode(), "streamed": True, "headers": [("X-API-Key", KEY)]})
@example(req={"path": "step", "body": json.dumps({"observation": [0.5] * 25}).encode(), "streamed": False,
              "headers": [("X-API-Key", KEY), ("Content-Type", "application/json")]})
@example(req={"path": "step", "body": json.dumps({"observation": [0] * 25}).encode(), "streamed": True,
              "headers": [("X-API-Key", KEY)]})
def test_fast_lane_and_fastapi_routes_answer_every_body_alike(lanes: Lanes, req: dict[str, Any]) -> None:
    url = {"step": f"/v1/episodes/{lanes.eid}/step", "step-unknown": "/v1/episodes/nope/step",
           "plan": "/v1/plan"}[req["path"]]
    answers = []
    for c in lanes.both:
        # streamed: no Content-Length, so a body past the limit is caught while it is read, not from its header
        content: Any = iter([req["body"]]) if req["streamed"] else req["body"]
        answers.append(c.post(url, content=content, headers=req["headers"]))
    fast, slow = answers
    event(f"{req['path']} {fast.status_code}")  # --hypothesis-show-statistics: which answers were explored
    assert fast.status_code == slow.status_code, (fast.text[:200], slow.text[:200])
    assert fast.status_code < 500, fast.text[:300]
    if fast.status_code == 200 and req["path"] == "plan":  # a fresh plan id and timings; all else the same
        a, b = fast.json(), slow.json()
        # without a seed each lane draws its own noise: then only what does not depend on the draw must agree (who
        # answered depends on it too: the classical planner answers when the drawn samples are much worse)
        drawn = ("plan_id", "timings") if "seed" in json.loads(req["body"]) else ("plan_id", "timings", "seed",
                                                                                   "best", "candidates", "planner",
                                                                                   "reason")
        for k in drawn:
            a.pop(k), b.pop(k)
        assert a == b
    else:
        assert fast.content == slow.content
    if fast.status_code >= 400:
        assert set(fast.json()["error"]) == {"code", "message", "field"}


def test_a_json_body_must_say_so_on_both_lanes_and_a_bodiless_write_need_not(lanes: Lanes) -> None:
    """What a page on another site can send without asking (fetch with mode no-cors: text/plain or no type) is
    refused; application/json, which a browser sends cross-site only after CORS, is what a body must carry."""
    plan = json.dumps(PLAN).encode()
    step = json.dumps({"observation": lanes.obs}).encode()
    for c in lanes.both:
        for url, body in ((f"/v1/episodes/{lanes.eid}/step", step), ("/v1/plan", plan),
                          ("/v1/episodes", json.dumps({"domain": "prisoner_escape", "plan_id": "0" * 32}).encode())):
            for headers in ({**W}, {**W, "Content-Type": "text/plain"}, {**W, "Content-Type": ""}):
                assert_error(c.post(url, content=body, headers=headers), 422, "bad_content_type", "Content-Type")
        # no body, no type: a copy is still a copy
        made = c.post(f"/v1/costmaps/{DEFAULT}/copy", headers=W)
        assert made.status_code == 201, made.text
        c.delete(f"/v1/costmaps/{made.json()['id']}", headers=W)


@pytest.mark.parametrize("sent", [{"Sec-Fetch-Site": "cross-site"}, {"Sec-Fetch-Site": "same-site"},
                                  {"Origin": "http://evil.example"}, {"Origin": "null"}],
                         ids=["cross-site", "same-site", "other-origin", "opaque"])
def test_a_write_from_a_page_on_another_origin_is_refused_on_both_lanes(lanes: Lanes, sent: dict) -> None:
    step = json.dumps({"observation": lanes.obs}).encode()
    for c in lanes.both:
        headers = {**W, "Content-Type": "application/json", **sent}
        assert_error(c.post(f"/v1/episodes/{lanes.eid}/step", content=step, headers=headers), 403, "cross_origin",
                     "Origin")
        assert_error(c.post(f"/v1/costmaps/{DEFAULT}/copy", headers={**W, **sent}), 403, "cross_origin", "Origin")
        assert_error(c.post("/v1/domains/prisoner_escape/reload", headers={**W, **sent}), 403, "cross_origin",
                     "Origin")


def test_a_write_from_the_same_origin_or_from_a_program_passes(lanes: Lanes) -> None:
    for c in lanes.both:
        for sent in ({}, {"Sec-Fetch-Site": "same-origin"}, {"Sec-Fetch-Site": "none"},
                     {"Origin": "http://testserver"}):
            made = c.post(f"/v1/costmaps/{DEFAULT}/copy", headers={**W, **sent})
            assert made.status_code == 201, (sent, made.text)
            c.delete(f"/v1/costmaps/{made.json()['id']}", headers=W)
