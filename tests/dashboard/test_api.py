"""The dashboard's discovery and HTTP interface (SPEC 18), on a folder of known content."""

from __future__ import annotations

import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")

from starlette.testclient import TestClient  # noqa: E402

from pneumpc.dashboard.app import create_app  # noqa: E402
from pneumpc.dashboard.discover import Catalog, load_series  # noqa: E402
from pneumpc.dashboard.live import LiveHub  # noqa: E402
from pneumpc.errors import PneumpcInputError  # noqa: E402
from pneumpc.rig.live import encode_json, encode_sample  # noqa: E402


def client(roots, **kw) -> TestClient:
    return TestClient(create_app(roots, **kw), base_url="http://127.0.0.1")


def test_runs_lists_the_reproduction_and_the_study(results):
    c = client([results])
    rows = {r["name"]: r for r in c.get("/api/runs").json()["runs"]}
    assert set(rows) == {"results/PTest5", "results/PTest6", "results/VTest6", "results/PTest1",
                         "results/PTest2", "studies/payload"}
    p5 = rows["results/PTest5"]
    assert (p5["kind"], p5["group"], p5["experiment"], p5["circuit"], p5["status"]) == \
        ("run", "results", "PTest5", "DPC", "complete")
    assert (p5["rmse_mm"], p5["msse_mm"], p5["energy_J"], p5["stalled"]) == (1.25, 0.125, 40.0, False)
    assert rows["results/PTest1"]["status"] == "failed" and rows["results/PTest1"]["rmse_mm"] is None
    assert rows["results/PTest2"]["status"] == "running"
    assert rows["studies/payload"]["kind"] == "study" and rows["studies/payload"]["runs"] == 3
    # the study's own runs are not in the table (a study can hold thousands)
    assert not any("/runs/" in n for n in rows)


def test_one_root_is_named_by_relative_paths(results):
    rows = client([results / "results"]).get("/api/runs").json()["runs"]
    names = sorted(r["name"] for r in rows)
    assert names == ["PTest1", "PTest2", "PTest5", "PTest6", "VTest6"]
    assert {r["group"] for r in rows} == {"results"}


def test_run_page_data_metrics_and_downsampled_series(results):
    c = client([results])
    r = c.get("/api/runs/results/PTest5").json()
    assert r["metrics"]["rmse_mm"] == 1.25 and r["status"]["status"] == "complete"
    s = r["series"]
    assert s["samples"] == 501 and s["stride"] == 1
    cols = s["columns"]
    assert len(cols["t_s"]) == 501 and cols["t_s"][-1] == pytest.approx(5.0)
    assert cols["yd_m"][-1] == pytest.approx(0.1)
    assert "pt_Pa" not in cols            # DPC: no tank reading (all NaN), not sent
    assert cols["mode"][:3] == [1.0, 1.0, 1.0]
    small = c.get("/api/runs/results/PTest5?max_points=100").json()["series"]
    assert small["stride"] == 6 and len(small["columns"]["t_s"]) == 85   # 0, 6, ..., 498 and the last
    assert small["columns"]["t_s"][-1] == pytest.approx(5.0)
    assert c.get("/api/runs/results/VTest6").json()["series"]["columns"]["pt_Pa"][0] == 6e5


def test_a_run_being_written_shows_its_parts(results):
    r = client([results]).get("/api/runs/results/PTest2").json()
    assert r["metrics"] is None and r["status"]["status"] == "running"
    assert r["series"]["samples"] == 200


def test_bad_names_and_parameters_are_refused(results):
    c = client([results])
    assert c.get("/api/runs/results/nope").status_code == 404
    assert "GET /api/runs" in c.get("/api/runs/results/nope").json()["error"]
    assert c.get("/api/runs/results/../../etc").status_code == 404
    assert c.get("/api/runs/..%2F..%2Fetc").status_code == 404
    assert c.get("/api/runs/results").status_code == 404        # a reproduction, not a run
    r = c.get("/api/runs/results/PTest5?max_points=-3")
    assert r.status_code == 400 and "max_points='-3'" in r.json()["error"]
    with pytest.raises(PneumpcInputError, match="max_points"):
        load_series(results / "results" / "PTest5", -1)
    with pytest.raises(PneumpcInputError, match="is not a folder"):
        Catalog([results / "missing"])


def test_study_table_and_pareto_front(results):
    c = client([results])
    s = c.get("/api/studies/studies/payload").json()
    assert s["keys"] == ["params.geometry.M"] and s["objectives"] == ["rmse_mm", "energy_system_J"]
    assert [r["pareto"] for r in s["rows"]] == [True, True, False]   # (3 mm, 60 J) is dominated
    assert [r["run_folder"] for r in s["rows"]] == ["runs/fp0", "runs/fp1", "runs/fp2"]
    # a study's run is reached through the study's name
    run = c.get("/api/runs/studies/payload/runs/fp0").json()
    assert run["metrics"]["rmse_mm"] == 1.0 and run["series"]["samples"] == 501
    assert c.get("/api/studies/results").status_code == 404


def test_page_and_assets_are_served_offline(results):
    c = client([results])
    page = c.get("/").text
    assert "/static/uPlot.iife.min.js" in page and "http" not in page.replace("http-equiv", "")
    js = c.get("/static/uPlot.iife.min.js")
    assert js.status_code == 200 and "uPlot" in js.text
    assert "Leon Sorokin" in c.get("/static/uPlot.LICENSE").text
    app_js = c.get("/static/app.js").text
    assert "https://" not in app_js and "http://" not in app_js


def test_host_header_guard(results):
    c = TestClient(create_app([results]), base_url="http://attacker.example")
    assert c.get("/api/runs").status_code == 400
    c2 = TestClient(create_app([results], allowed_hosts=["*"]), base_url="http://rig-pc.lab")
    assert c2.get("/api/runs").status_code == 200


def test_stop_is_refused_without_allow_stop_or_the_token(results):
    hub = LiveHub(token=None)
    hub.feed(encode_json("I", {"experiment": "PTest5"}), ("127.0.0.1", 9))
    c = client([results], live=hub)
    r = c.post("/api/stop", headers={"X-Pneumpc-Token": "anything"})
    assert r.status_code == 403 and "--allow-stop" in r.json()["message"]
    hub2 = LiveHub(token="s3cret")
    hub2.feed(encode_json("I", {"experiment": "PTest5"}), ("127.0.0.1", 9))
    c2 = client([results], live=hub2)
    for kw in ({}, {"headers": {"X-Pneumpc-Token": "wrong"}}, {"json": {"token": "s3cre"}}, {"content": b"{"}):
        r = c2.post("/api/stop", **kw)
        assert r.status_code == 403, kw
    assert hub2.stop_requested is None                   # nothing changed
    assert c2.get("/api/stop").status_code == 405        # only POST
    assert c2.get("/api/live/state").json()["stats"]["stop_requested"] is False


def test_live_hub_batches_samples_in_order():
    hub = LiveHub()
    hub.feed(encode_json("I", {"experiment": "PTest5", "circuit": "DPC"}), ("127.0.0.1", 5))
    for k in range(10):
        hub.feed(encode_sample({"k": k, "t_s": k * 0.01, "y_m": 0.001 * k, "fallback": "overrun" if k == 3 else ""}))
    hub.feed(b"garbage")
    hub.feed(b"S123")
    assert hub.seq == 10 and hub.bad == 2
    got = hub.since(4)
    assert [s["k"] for s in got] == [4, 5, 6, 7, 8, 9]
    assert hub.since(0, limit=3)[0]["k"] == 7
    assert hub.samples[3]["fallback"] == 1.0 and hub.samples[2]["fallback"] == 0.0
    assert hub.samples[0]["pa_Pa"] is None               # not given: NaN -> null
    snap = hub.snapshot()
    assert snap["info"]["experiment"] == "PTest5" and snap["stats"]["received"] == 10
    hub.feed(encode_json("E", {"status": "complete"}))
    assert hub.snapshot()["end"] == {"status": "complete"}
    hub.feed(encode_json("I", {"experiment": "VTest6"}))  # a new run starts afresh
    assert hub.snapshot()["end"] is None and len(hub.samples) == 0


def test_live_events_stream_json_batches():
    import asyncio
    import json

    hub = LiveHub()
    for k in range(5):
        hub.feed(encode_sample({"k": k, "t_s": k * 0.01}))

    async def take(n):
        out = []
        gen = hub.events(push_s=0.01)
        async for ev in gen:
            out.append(ev)
            if len(out) == 2:
                for k in range(5, 8):
                    hub.feed(encode_sample({"k": k, "t_s": k * 0.01}))
            if len(out) >= n:
                break
        await gen.aclose()
        return out

    evs = asyncio.run(take(3))
    assert evs[0].startswith("retry:")
    first, second = (json.loads(e[len("data: "):]) for e in evs[1:3])
    assert [s["k"] for s in first["samples"]] == [0, 1, 2, 3, 4] and "info" in first
    assert [s["k"] for s in second["samples"]] == [5, 6, 7] and "info" not in second
