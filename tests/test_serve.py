"""cueball serve: every endpoint through FastAPI's test client, every bad-request case, and the
results produced against the library's own functions (the server adds transport, not physics)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi.testclient import TestClient  # noqa: E402

from cueball.imagination import imagine  # noqa: E402
from cueball.physics import simulate  # noqa: E402
from cueball.predictors import get  # noqa: E402
from cueball.serve import ServeConfig, create_app  # noqa: E402
from cueball.service import DEFAULT_MODELS, Limits, Predictors, model_name  # noqa: E402
from cueball.world import World  # noqa: E402

MODEL = "shipped:oc-rect-1b"


@pytest.fixture(scope="module")
def preds():
    return Predictors([MODEL])


@pytest.fixture(scope="module")
def client(preds, tmp_path_factory):
    results = tmp_path_factory.mktemp("results")
    (results / "report.md").write_text("# Report\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\n"
                                       "[video](imagine/x.mp4) ![fig](fig.png)\n")
    (results / "fig.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    (results / "sub").mkdir()
    (results / "sub" / "summary.md").write_text("# Demo\n")
    (results.parent / "secret.txt").write_text("do not serve")
    cfg = ServeConfig(models=(MODEL,), results=str(results), limits=Limits(max_balls=4,
                                                                           max_frames=80))
    with TestClient(create_app(cfg, preds)) as c:
        yield c


def world_of(client, **kw):
    r = client.post("/api/world", json={"family": "rect", "balls": 2, "seed": 5, **kw})
    assert r.status_code == 200, r.text
    return r.json()


def test_page_and_static_files_are_served(client):
    page = client.get("/")
    assert page.status_code == 200 and "<canvas id=\"table\"" in page.text
    assert "/static/app.js" in page.text and "http" not in page.text.split("<body>")[1]
    js = client.get("/static/app.js")
    assert js.status_code == 200 and "/api/imagine" in js.text
    assert "http://" not in js.text and "https://" not in js.text  # nothing from the internet
    assert client.get("/static/style.css").status_code == 200


def test_info_lists_models_families_and_limits(client):
    info = client.get("/api/info").json()
    names = [m["name"] for m in info["models"]]
    assert names == ["oc-rect-1b", "cv", "oracle"]
    assert info["models"][0]["learned"] and not info["models"][1]["learned"]
    assert "polygon" in info["families"] and info["limits"]["max_balls"] == 4
    assert info["results"] is True and info["force_range"] == [30000.0, 80000.0]


def test_the_default_models_suggest_the_model_meant_for_each_world():
    """1-ball rect worlds (reach, bank) get the small planning network, big tables the paper's
    1-ball OC, several balls on rectangles the interaction model, other tables the mixed one."""
    preds = Predictors(DEFAULT_MODELS)
    assert preds.suggest("rect", 1) == ["oc-small-rect-1b", "cv"]
    assert preds.suggest("rect-large", 1) == ["oc-rect-1b", "cv"]
    assert preds.suggest("rect", 2) == ["ioc-rect-3b", "cv"]
    assert preds.suggest("polygon", 1) == ["oc-mixed-1b", "cv"]
    assert preds.suggest("polygon", 3) == ["oc-rect-3b", "cv"]


def test_world_is_seeded_and_drawn(client):
    a, b = world_of(client), world_of(client)
    assert a["world"] == b["world"] and a["seed"] == 5
    w = World.from_dict(a["world"])
    assert w.n_balls == 2 and np.all(w.forces == 0)  # at rest: the page pushes
    pic = a["picture"]
    assert pic["png"].startswith("data:image/png;base64,") and pic["width"] > 100
    lo, hi = w.table.bounds
    # the picture covers the table and its wall band, at the stated mapping
    assert pic["origin"][0] < lo[0] and pic["origin"][0] + pic["width"] * pic["pixel_size"] > hi[0]
    assert a["suggested"] == ["oc-rect-1b", "cv"]
    other = world_of(client, seed=6)
    assert other["world"] != a["world"]
    fresh = client.post("/api/world", json={"family": "polygon", "balls": 1}).json()
    assert fresh["seed"] >= 0 and fresh["family"] == "polygon"


def test_simulate_equals_the_simulator(client):
    w = World.from_dict(world_of(client)["world"])
    w = w.replace(forces=np.array([[40000.0, 10000.0], [0.0, -30000.0]]))
    r = client.post("/api/simulate", json={"world": w.to_dict(), "frames": 30}).json()
    np.testing.assert_allclose(r["positions"], simulate(w, 30).positions[0], atol=1e-3)


def test_imagine_returns_truth_and_each_predictor(client, preds):
    rec = world_of(client)
    force = [50000.0, -20000.0]
    r = client.post("/api/imagine", json={"world": rec["world"], "ball": 1, "force": force,
                                          "frames": 40, "models": ["oracle", "cv", "oc-rect-1b"]})
    assert r.status_code == 200, r.text
    out = r.json()
    w = World.from_dict(rec["world"])
    forces = np.zeros((2, 2))
    forces[1] = force
    w = w.replace(forces=forces)
    true = simulate(w, 40).positions[0]
    np.testing.assert_allclose(out["truth"], true, atol=1e-3)
    np.testing.assert_allclose(out["imagined"]["oracle"], true, atol=1e-3)  # the Oracle is exact
    assert max(out["error_px"]["oracle"]) < 0.01
    oc = imagine(preds["oc-rect-1b"], [w], 40)[0]
    np.testing.assert_allclose(out["imagined"]["oc-rect-1b"], oc, atol=2e-3)
    err = np.linalg.norm(oc - true, axis=-1).mean(axis=1)
    np.testing.assert_allclose(out["error_px"]["oc-rect-1b"], err, atol=0.01)
    assert len(out["truth"]) == 41 and set(out["seconds"]) == {"truth", "oracle", "cv",
                                                               "oc-rect-1b"}
    np.testing.assert_allclose(out["truth"][0], w.positions, atol=5e-4)  # frame 0: the world


def test_glimpses_are_what_the_model_sees(client, preds):
    rec = world_of(client)
    w = World.from_dict(rec["world"])
    traj = simulate(w.replace(forces=np.array([[60000.0, 0.0], [0.0, 0.0]])), 6).positions[0]
    r = client.post("/api/glimpses", json={"world": rec["world"], "model": "oc-rect-1b",
                                           "positions": traj.tolist()}).json()
    assert r["kind"] == "oc" and len(r["balls"]) == 2 and len(r["balls"][0]) == 4
    assert all(src.startswith("data:image/png;base64,") for b in r["balls"] for src in b)
    # views() renders what step() stacks: step the model along the frames and compare
    pred = preds["oc-rect-1b"]
    state = pred.reset([w])
    for t in range(len(traj)):
        _, state = pred.step(state, traj[t][None], np.zeros((1, 2, 2)) if t == 0 else None)
    views = pred.views(w, traj)
    np.testing.assert_allclose(views, state["images"].float().numpy(), atol=1e-6)
    early = pred.views(w, traj[:2])  # before 4 frames, frame 0 repeats (as in training)
    np.testing.assert_allclose(early[:, 0], early[:, 2], atol=1e-6)


def test_plan_reach_with_the_oracle_hits_and_is_scored(client):
    rec = world_of(client, balls=1, seed=11)
    w = World.from_dict(rec["world"])
    lo, hi = w.table.bounds
    target = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2]
    if np.linalg.norm(np.array(target) - w.positions[0]) < 80:
        target = [lo[0] + 0.25 * (hi[0] - lo[0]), lo[1] + 0.25 * (hi[1] - lo[1])]
    r = client.post("/api/plan", json={"world": rec["world"], "task": "reach", "target": target,
                                       "model": "oracle"})
    assert r.status_code == 200, r.text
    p = r.json()
    assert p["score"]["hit_25"] and p["score"]["min_distance"] <= 25
    assert len(p["last_generation"]) == 16 and len(p["truth"]) == p["horizon"] + 1
    assert 30000 - 1 <= p["magnitude"] <= 80000 + 1
    # the executed push is the simulator's: re-simulate it here
    again = simulate(w.replace(forces=np.array([p["force"]])), p["horizon"]).positions[0]
    np.testing.assert_allclose(p["truth"], again, atol=0.05)  # force rounded to 0.1 N


def test_plan_hit_and_bank(client):
    rec = world_of(client, balls=2, seed=3)
    hit = client.post("/api/plan", json={"world": rec["world"], "task": "intercept",
                                         "target_ball": 1, "model": "cv"}).json()
    assert hit["task"] == "intercept" and hit["score"]["collided"] in (True, False)
    assert hit["score"]["collided"] == (hit["score"]["min_distance"] == 0)
    w = World.from_dict(rec["world"])
    lo, hi = w.table.bounds
    bank = client.post("/api/plan", json={"world": rec["world"], "task": "bank", "model": "cv",
                                          "target": [(lo[0] + hi[0]) / 2, lo[1] + 60]}).json()
    assert bank["task"] == "bank" and "wall_contact_frame" in bank["score"]


def test_timing_is_recorded(client):
    assert client.post("/api/timing", json={"first_picture_ms": 120.5}).json() == {"ok": True}
    assert {"first_picture_ms": 120.5} in client.get("/api/timings").json()["timings"]


def test_results_view_renders_markdown_and_serves_files(client):
    index = client.get("/results/")
    assert index.status_code == 200 and "report.md" in index.text and "sub/summary.md" in index.text
    page = client.get("/results/report.md")
    assert page.status_code == 200 and "<table>" in page.text
    assert '<video controls preload="metadata" src="imagine/x.mp4">' in page.text
    assert client.get("/results/fig.png").content.startswith(b"\x89PNG")


BAD = [
    ("/api/world", {"family": "hexagon"}, "unknown family"),
    ("/api/world", {"balls": 5}, "balls must be in 1..4"),
    ("/api/world", {"balls": "two"}, "balls"),
    ("/api/world", {"seed": -1}, "seed"),
    ("/api/world", {"colour": "red"}, "colour"),
    ("/api/simulate", {"world": {"positions": [[1, 2]]}}, "bad world"),
    ("/api/imagine", {"world": "W", "force": [1, 2], "models": ["nope"]}, "unknown model"),
    ("/api/imagine", {"world": "W", "force": [1, 2], "frames": 81}, "frames must be in 1..80"),
    ("/api/imagine", {"world": "W", "force": [1, 2], "frames": 0}, "frames must be in 1..80"),
    ("/api/imagine", {"world": "W", "force": [1e6, 0]}, "force must be"),
    ("/api/imagine", {"world": "W", "force": [1, 2, 3]}, "force must be"),
    ("/api/imagine", {"world": "W", "force": [1, 2], "ball": 2}, "ball must be in 0..1"),
    ("/api/imagine", {"world": "W", "force": [1, 2], "models": []}, "at least one"),
    ("/api/imagine", {"world": "W"}, "force"),
    ("/api/glimpses", {"world": "W", "model": "cv", "positions": [[[1, 2], [3, 4]]]},
     "not a learned model"),
    ("/api/glimpses", {"world": "W", "model": "oc-rect-1b", "positions": [[[1, 2]]]},
     "positions must be"),
    ("/api/plan", {"world": "W", "task": "reach", "model": "cv"}, "needs a target"),
    ("/api/plan", {"world": "W", "task": "reach", "target": [-9999, 0], "model": "cv"},
     "on the table"),
    ("/api/plan", {"world": "W", "task": "intercept", "target_ball": 0, "model": "cv"}, "differ"),
    ("/api/plan", {"world": "W", "task": "fly", "model": "cv"}, "task"),
    ("/api/plan", {"world": "W", "target": [1, 1], "model": "nope"}, "unknown model"),
    ("/api/timing", {"first_picture_ms": -1}, "first_picture_ms"),
]


@pytest.mark.parametrize(("path", "body", "message"), BAD, ids=[f"{p}-{m}" for p, _, m in BAD])
def test_bad_requests_get_a_4xx_with_one_line(client, path, body, message):
    if body.get("world") == "W":
        body = {**body, "world": world_of(client)["world"]}
    r = client.post(path, json=body)
    assert 400 <= r.status_code < 500, (r.status_code, r.text)
    err = r.json()["error"]
    assert message in err and "\n" not in err and "Traceback" not in err


def test_too_many_balls_in_a_posted_world(client):
    w = World.from_dict(world_of(client)["world"])
    big = World(w.table, [[100.0 + 60 * i, 100.0] for i in range(5)])
    r = client.post("/api/simulate", json={"world": big.to_dict(), "frames": 5})
    assert r.status_code == 400 and "too many balls" in r.json()["error"]


def test_malformed_json_and_unknown_paths(client):
    r = client.post("/api/imagine", content=b"{not json", headers={"content-type":
                                                                   "application/json"})
    assert r.status_code == 400 and r.json()["error"] == "malformed JSON body"
    assert client.get("/api/nothing").status_code == 404
    assert client.get("/results/missing.md").status_code == 404


@pytest.mark.parametrize("path", ["/results/..%2fsecret.txt", "/results/%2e%2e/secret.txt",
                                  "/results/sub/..%2f..%2fsecret.txt", "/results//etc/passwd"])
def test_path_traversal_in_the_results_view_is_refused(client, path):
    r = client.get(path)
    assert r.status_code == 404 and "do not serve" not in r.text


def test_a_server_without_results_says_so(preds):
    with TestClient(create_app(ServeConfig(models=(MODEL,)), preds)) as c:
        r = c.get("/results/report.md")
        assert r.status_code == 404 and "--results" in r.json()["error"]
        assert c.get("/api/info").json()["results"] is False


def test_config_and_model_errors_are_clear(tmp_path):
    with pytest.raises(ValueError, match="not a folder"):
        ServeConfig(results=str(tmp_path / "none"))
    with pytest.raises(ValueError, match="port"):
        ServeConfig(port=70000)
    with pytest.raises(ValueError, match="two models"):
        Predictors([MODEL, MODEL])
    assert model_name("runs/oc-1b/model.safetensors") == "oc-1b"
    assert model_name("shipped:oc-mixed-1b") == "oc-mixed-1b"
    assert get("cv").kind == "cv"


def test_serve_command_rejects_bad_options(capsys, tmp_path):
    from cueball.cli import main

    assert main(["serve", "--results", str(tmp_path / "none")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["serve", "--models", str(tmp_path / "none.safetensors")]) == 2
    err = capsys.readouterr().err
    assert "error" in err and "Traceback" not in err


def test_limits_are_checked_before_the_world_is_validated(client):
    w = world_of(client)["world"]
    many = {**w, "table": {"vertices": [[float(i), float(i * i % 97)] for i in range(3000)]}}
    r = client.post("/api/simulate", json={"world": many, "frames": 5})
    assert r.status_code == 400 and "too many table vertices: 3000" in r.json()["error"]
    crowd = {**w, "positions": [[100.0, 100.0]] * 500}
    r = client.post("/api/simulate", json={"world": crowd, "frames": 5})
    assert r.status_code == 400 and "too many balls: 500" in r.json()["error"]


def test_too_fast_or_too_light_balls_are_refused(client):
    w = world_of(client)["world"]
    fast = {**w, "velocities": [[9e8, 1.0], [0.0, 0.0]]}
    r = client.post("/api/simulate", json={"world": fast, "frames": 5})
    assert r.status_code == 400 and "px/frame" in r.json()["error"]
    light = {**w, "masses": [1e-9, 1.0]}
    r = client.post("/api/imagine", json={"world": light, "force": [80000.0, 0.0]})
    assert r.status_code == 400 and "px/frame" in r.json()["error"]
    r = client.post("/api/plan", json={"world": light, "target": [100, 100], "model": "cv"})
    assert r.status_code == 400 and "too light" in r.json()["error"]


@pytest.mark.parametrize("positions", [[[[1, 2]], [[1, 2, 3]]], [[[1, 2]], []],
                                       [[[1e200, 1e200], [1, 1]]]])
def test_bad_glimpse_positions_are_a_4xx(client, positions):
    r = client.post("/api/glimpses", json={"world": world_of(client)["world"],
                                           "model": "oc-rect-1b", "positions": positions})
    assert r.status_code == 400 and "positions must be" in r.json()["error"]


def test_plans_are_the_same_under_concurrent_requests(client):
    from concurrent.futures import ThreadPoolExecutor

    w = World.from_dict(world_of(client, balls=1, seed=21)["world"])
    lo, hi = w.table.bounds
    bodies = [{"world": w.to_dict(), "target": [lo[0] + f * (hi[0] - lo[0]), (lo[1] + hi[1]) / 2],
               "model": "cv", "seed": s} for s, f in ((0, 0.3), (1, 0.7))]
    alone = [client.post("/api/plan", json=b).json()["force"] for b in bodies]
    with ThreadPoolExecutor(4) as ex:
        together = list(ex.map(lambda b: client.post("/api/plan", json=b).json()["force"],
                               bodies * 2))
    assert together == alone * 2


def test_a_loopback_server_refuses_other_host_names(client):
    bad = client.get("/api/info", headers={"host": "evil.example"})
    assert bad.status_code == 400 and "unknown Host header" in bad.json()["error"]  # JSON
    assert client.get("/api/info", headers={"host": "[::1]:8000"}).status_code == 200
    assert client.get("/api/info", headers={"host": "localhost:8000"}).status_code == 200


@pytest.mark.parametrize("host", ["127.0.0.2", "127.255.0.9", "::1", "localhost"])
def test_every_loopback_address_is_loopback(preds, host):
    """By address class, not spelling: 127.0.0.0/8 and ::1 answer loopback names only."""
    from cueball.service import is_loopback

    assert is_loopback(host)
    own = f"[{host}]" if ":" in host else host
    with TestClient(create_app(ServeConfig(host=host, models=(MODEL,)), preds)) as c:
        assert c.get("/api/info", headers={"host": "attacker.example"}).status_code == 400
        assert c.get("/api/info", headers={"host": f"{own}:8000"}).status_code == 200


@pytest.mark.parametrize(("host", "loopback"), [("0.0.0.0", False), ("10.1.2.3", False),
                                                ("myhost.example", False), ("::", False)])
def test_other_addresses_are_not_loopback(host, loopback):
    from cueball.service import is_loopback

    assert is_loopback(host) is loopback


@pytest.mark.parametrize("host", ["999.1.1.1", "1.2.3", "-bad-", "a b", ""])
def test_a_bad_host_fails_before_a_url_is_printed(capsys, host):
    from cueball.cli import main

    assert main(["serve", f"--host={host}", "--models", "cv"]) == 2
    out = capsys.readouterr()
    assert "http://" not in out.out and "must be an IP address or a host name" in out.err


def test_results_index_escapes_file_names(preds, tmp_path):
    (tmp_path / "<b>x.md").write_text("# x\n")
    (tmp_path / "a#b.md").write_text("# y\n")
    with TestClient(create_app(ServeConfig(models=(MODEL,), results=str(tmp_path)), preds)) as c:
        page = c.get("/results/").text
        assert "<b>x.md" not in page and "&lt;b&gt;x.md" in page
        assert 'href="/results/a%23b.md"' in page
        assert c.get("/results/a%23b.md").status_code == 200


def test_results_markdown_is_sanitised_and_files_carry_a_no_script_policy(preds, tmp_path):
    (tmp_path / "x.md").write_text("# T\n\n<script>alert(1)</script>\n\n"
                                   "<img src=a onerror=alert(2)>\n\n[l](javascript:alert(3))\n")
    (tmp_path / "p.html").write_text("<script>alert(4)</script>")
    with TestClient(create_app(ServeConfig(models=(MODEL,), results=str(tmp_path)), preds)) as c:
        page = c.get("/results/x.md")
        assert page.status_code == 200 and "<h1>T</h1>" in page.text
        for bad in ("<script", "onerror", "javascript:"):
            assert bad not in page.text.lower()
        for path in ("/results/x.md", "/results/p.html", "/results/"):
            r = c.get(path)
            assert "script-src" not in r.headers["content-security-policy"]  # default: none
            assert r.headers["content-security-policy"].startswith("default-src 'none'")
            assert r.headers["x-content-type-options"] == "nosniff"


def test_odd_results_paths_are_404_without_the_absolute_path(preds, tmp_path):
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    with TestClient(create_app(ServeConfig(models=(MODEL,), results=str(tmp_path)), preds)) as c:
        for path in ("loop", "a%00b.md", "x" * 5000, "loop/y"):
            r = c.get(f"/results/{path}")
            assert r.status_code == 404, path
            assert str(tmp_path) not in r.text and len(r.text) < 400


def test_a_body_over_the_limit_is_refused_before_it_is_parsed(client):
    big = b'{"world": "' + b"x" * (3 << 20) + b'"}'
    r = client.post("/api/simulate", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "over 2 MB" in r.json()["error"]

    def chunks():
        yield b'{"family": "rect"}'

    r = client.post("/api/world", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 411
    assert client.get("/api/info").status_code == 200


@pytest.mark.parametrize(("path", "body"), [
    ("/api/world", {"balls": True}), ("/api/world", {"balls": "2"}),
    ("/api/world", {"seed": "100"}), ("/api/plan", {"world": "W", "seed": True}),
    ("/api/imagine", {"world": "W", "force": ["30000", 0]}),
    ("/api/simulate", {"world": "W", "frames": "10"}),
])
def test_true_and_strings_are_not_numbers(client, path, body):
    if body.get("world") == "W":
        body = {**body, "world": world_of(client)["world"]}
    r = client.post(path, json=body)
    assert r.status_code == 400, r.text


def test_a_world_with_true_or_strings_for_numbers_is_refused(client):
    w = world_of(client)["world"]
    for bad in (True, "100"):
        w2 = {**w, "positions": [[bad, w["positions"][0][1]]]}
        r = client.post("/api/simulate", json={"world": w2, "frames": 5})
        assert r.status_code == 400 and "must be numeric" in r.json()["error"], r.text
