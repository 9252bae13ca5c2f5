"""The Python bindings against the real libstdgen.so (lavapipe in CI, STDGEN_VALIDATION=1)."""

import gc
import json
import struct
import time
import weakref

import numpy as np
import pytest

import stdgen

# Odd, unequal axes so a swapped or rounded grid shows; small so lavapipe takes well under a second.
GRID = (21, 19, 33)


def assert_layer_consistent(layer):
    n = layer.vertex_count
    assert n > 0 and layer.index_count > 0 and layer.index_count % 3 == 0
    assert layer.positions.shape == (n, 3) and layer.positions.dtype == np.float32
    assert layer.normals.shape == (n, 3) and layer.normals.dtype == np.float32
    assert layer.colors.shape == (n, 4) and layer.colors.dtype == np.float32
    assert layer.indices.shape == (layer.index_count // 3, 3) and layer.indices.dtype == np.uint32
    assert int(layer.indices.max()) < n
    assert np.isfinite(layer.positions).all() and np.isfinite(layer.normals).all()
    lengths = np.linalg.norm(layer.normals, axis=1)
    # Unit length (to f32 rounding) or exactly zero for a vertex no triangle uses.
    assert np.all((np.abs(lengths - 1) < 1e-4) | (lengths == 0)), lengths.min()
    assert layer.colors.min() >= 0 and layer.colors.max() <= 1
    # The view's bounds are the positions' bounds (bitwise: both are the same f32 values).
    np.testing.assert_array_equal(layer.positions.min(axis=0), np.array(layer.bounds_min, np.float32))
    np.testing.assert_array_equal(layer.positions.max(axis=0), np.array(layer.bounds_max, np.float32))


def test_reference_sync_counts_match_the_views_and_the_copy(ctx):
    with ctx.generate_reference(grid=GRID) as result:
        assert len(result) == 3
        assert [layer.name for layer in result.layers()] == ["body", "cloth", "hair"]
        for i, layer in enumerate(result.layers()):
            assert_layer_consistent(layer)
            assert layer.uvs is None  # the C ABI generates no texture coordinates yet
            copy = result.copy_layer(i)
            assert set(copy) == {"positions", "normals", "colors", "indices"}
            # The copy path (stdgen_result_layer_copy) and the zero-copy views hold the same data.
            np.testing.assert_array_equal(copy["positions"], layer.positions)
            np.testing.assert_array_equal(copy["normals"], layer.normals)
            np.testing.assert_array_equal(copy["colors"], layer.colors)
            np.testing.assert_array_equal(copy["indices"].reshape(-1, 3), layer.indices)
        assert result.layer("cloth").index == 1


def test_copy_layer_applies_frame_winding_and_formats(ctx):
    with ctx.generate_reference(grid=GRID) as result:
        body = result.layer("body")
        c = result.copy_layer(0, frame="unreal", winding="cw", index_format="auto", color_format="unorm8")
        x, y, z = body.positions.T.astype(np.float64)
        expected = np.stack([100 * z, -100 * x, 100 * y], axis=1)
        np.testing.assert_allclose(c["positions"], expected, rtol=1e-6, atol=1e-6)
        nx, ny, nz = body.normals.T
        np.testing.assert_array_equal(c["normals"], np.stack([nz, -nx, ny], axis=1))
        assert c["indices"].dtype == np.uint16  # a few hundred vertices fit 16 bits
        np.testing.assert_array_equal(c["indices"].reshape(-1, 3), body.indices[:, [0, 2, 1]])
        assert c["colors"].dtype == np.uint8
        np.testing.assert_array_equal(c["colors"], np.round(255 * body.colors.astype(np.float64)).astype(np.uint8))
        only = result.copy_layer(0, attributes=("indices",))
        assert list(only) == ["indices"] and only["indices"].dtype == np.uint32


def test_levels_of_detail_share_the_vertices_and_copy_in_the_engines_winding(ctx):
    # A grid where every layer (the hair too) still simplifies to a quarter within the 1 % error cap.
    with ctx.generate_reference(grid=(64, 64, 96), lods=[0.5, 0.25]) as result:
        for i, layer in enumerate(result.layers()):
            assert result.lod_count(i) == 3
            l0 = result.lod(i, 0)
            np.testing.assert_array_equal(l0["indices"].reshape(-1, 3), layer.indices)
            assert l0["ratio"] == 1.0 and l0["error"] == 0.0
            prev = l0
            for k, ratio in ((1, 0.5), (2, 0.25)):
                lv = result.lod(i, k)
                assert 0 < lv["triangle_count"] < prev["triangle_count"], (layer.name, k)
                assert lv["ratio"] == ratio
                assert 0 < lv["screen_coverage"] < prev["screen_coverage"] or k == 1
                assert lv["indices"].max() < layer.vertex_count
                c = result.copy_layer(i, winding="cw", attributes=("indices",), lod=k)
                np.testing.assert_array_equal(c["indices"].reshape(-1, 3), lv["indices"].reshape(-1, 3)[:, [0, 2, 1]])
                prev = lv
        bad(lambda: result.lod(0, 3), "STDGEN_STATUS_INVALID_ARGUMENT", "lod 3")
        bad(lambda: result.copy_layer(0, lod=9), "STDGEN_STATUS_INVALID_ARGUMENT", "lod 9")
        bad(lambda: result.lod(5, 0), "STDGEN_STATUS_INVALID_ARGUMENT", "5")
    bad(lambda: ctx.generate_reference(grid=GRID, lods=[0.5, 0.6]), "STDGEN_STATUS_INVALID_ARGUMENT", "0.6")
    bad(lambda: ctx.generate_reference(grid=GRID, lods=99), "STDGEN_STATUS_INVALID_ARGUMENT", "99")


def test_job_polled_to_done_gives_the_same_character_as_the_sync_call(ctx):
    with ctx.generate_reference(grid=GRID) as sync:
        expected = [(layer.name, layer.positions.copy(), layer.indices.copy()) for layer in sync.layers()]
    with ctx.submit_reference(grid=GRID) as job:
        order = {"queued": 0, "running": 1, "done": 2}
        seen = []
        polls = 0
        deadline = time.monotonic() + 60
        while True:
            p = job.poll()
            polls += 1
            assert p.state in order, p
            assert 0 <= p.fraction <= 1 and 0 <= p.stage <= 4 and p.status == 0
            if not seen or seen[-1] != p.state:
                seen.append(p.state)
            if p.finished:
                break
            assert time.monotonic() < deadline, "job did not finish in 60 s"
            time.sleep(0.002)
        assert [order[s] for s in seen] == sorted(order[s] for s in seen), seen
        assert seen[-1] == "done" and p.stage == 4 and p.fraction == 1, p
        assert job.wait(0) is True
        with job.take_result() as result:
            got = [(layer.name, layer.positions, layer.indices) for layer in result.layers()]
            assert [g[0] for g in got] == [e[0] for e in expected]
            for (_, pos, idx), (_, epos, eidx) in zip(got, expected):
                np.testing.assert_array_equal(pos, epos)
                np.testing.assert_array_equal(idx, eidx)
        with pytest.raises(stdgen.StdgenError) as e:
            job.take_result()  # once only
        assert e.value.status_name == "STDGEN_STATUS_NOT_READY"


def test_layer_arrays_are_read_only_and_keep_the_result_alive(ctx):
    result = ctx.generate_reference(grid=GRID)
    layer = result.layer(0)
    arrays = [layer.positions, layer.normals, layer.colors, layer.indices]
    copies = [a.copy() for a in arrays]
    for a in arrays:
        assert not a.flags.writeable and not a.flags.owndata
        with pytest.raises(ValueError):
            a[0] = 0
        with pytest.raises(ValueError):
            a.flags.writeable = True
    handle_alive = result._handle._finalizer
    result_ref = weakref.ref(result)
    del result, layer
    gc.collect()
    assert result_ref() is None, "the Result object itself is not kept"
    assert handle_alive.alive, "the C result was destroyed while arrays still point into it"
    for a, c in zip(arrays, copies):
        np.testing.assert_array_equal(a, c)
    # A view of a view keeps it too.
    tail = arrays[0][1:]
    del arrays, a, c
    gc.collect()
    assert handle_alive.alive
    np.testing.assert_array_equal(tail, copies[0][1:])
    del tail
    gc.collect()
    assert not handle_alive.alive, "the C result outlived every reference to it"


def test_close_invalidates_the_object_but_not_its_arrays(ctx):
    result = ctx.generate_reference(grid=GRID)
    positions = result.layer(0).positions
    expected = positions.copy()
    freed = result._handle._finalizer
    result.close()
    result.close()  # idempotent
    assert result.closed
    with pytest.raises(ValueError, match="Result is closed"):
        result.layer(0)
    assert freed.alive
    np.testing.assert_array_equal(positions, expected)
    del positions
    gc.collect()
    assert not freed.alive, "the C result outlived its closed Result and its last array"
    # Without arrays, close() destroys the C result at once.
    other = ctx.generate_reference(grid=GRID)
    other_freed = other._handle._finalizer
    other.close()
    assert not other_freed.alive
    with stdgen.Context() as c:
        pass
    assert c.closed
    with pytest.raises(ValueError, match="Context is closed"):
        c.generate_reference(grid=GRID)


def test_result_keeps_its_context_alive():
    context = stdgen.Context()
    result = context.generate_reference(grid=GRID)
    ctx_finalizer = context._handle._finalizer
    del context
    gc.collect()
    assert ctx_finalizer.alive, "the context was destroyed while its result lives"
    assert result.layer(0).vertex_count > 0
    result.close()
    del result
    gc.collect()
    assert not ctx_finalizer.alive, "the context outlived its last result"


def test_cancelled_job(ctx):
    # The default grid (256 x 256 x 384) takes seconds on lavapipe: cancel it once it is running.
    with ctx.submit_reference() as job:
        deadline = time.monotonic() + 60
        while job.poll().state == "queued" or job.poll().stage == 0:
            assert time.monotonic() < deadline
            time.sleep(0.002)
        job.cancel()
        assert job.wait(30_000) is True
        p = job.poll()
        assert p.state == "cancelled" and p.status == 500, p
        with pytest.raises(stdgen.StdgenError) as e:
            job.take_result()
        assert e.value.status_name == "STDGEN_STATUS_CANCELLED" and e.value.status == 500


def test_closing_a_running_job_cancels_it(ctx):
    job = ctx.submit_reference()
    deadline = time.monotonic() + 60
    while job.poll().stage == 0:
        assert time.monotonic() < deadline
        time.sleep(0.002)
    t = time.monotonic()
    job.close()  # no progress callback: stdgen_job_release, returns at once
    assert time.monotonic() - t < 0.1
    with pytest.raises(ValueError, match="Job is closed"):
        job.poll()
    # Its thread ends by itself.
    count = stdgen.ffi.new("uint32_t *", 1)
    while time.monotonic() < deadline:
        assert stdgen.lib.stdgen_job_threads(count) == 0
        if count[0] == 0:
            break
        time.sleep(0.005)
    assert count[0] == 0


def bad(call, status_name, *fragments):
    with pytest.raises(stdgen.StdgenError) as e:
        call()
    assert e.value.status_name == status_name, e.value
    assert str(e.value).startswith(status_name + ": ")
    for f in fragments:
        assert f in e.value.message, (f, e.value.message)


def test_bad_arguments_raise_stdgen_error_naming_the_value(ctx, tmp_path):
    inv = "STDGEN_STATUS_INVALID_ARGUMENT"
    # Refused by the library.
    bad(lambda: ctx.generate_reference(grid=(0, 0, 7)), inv, "0x0x7")
    bad(lambda: ctx.generate_reference(grid=(5000, 32, 48)), inv, "5000")
    bad(lambda: ctx.submit_reference(grid=(1, 32, 48)), inv, "1")
    bad(lambda: ctx.generate_reference(grid=GRID, memory_budget=1000), "STDGEN_STATUS_OVER_BUDGET", "1000")
    bad(lambda: stdgen.Context(device_index=99), "STDGEN_STATUS_NO_DEVICE", "99")
    missing = str(tmp_path / "no-such-weights.safetensors")
    bad(lambda: ctx.load_model(missing), "STDGEN_STATUS_IO", missing)
    with ctx.generate_reference(grid=GRID) as result:
        bad(lambda: result.layer(7), inv, "7")
        bad(lambda: result.copy_layer(3), inv, "3")
        out = str(tmp_path / "no-such-dir" / "x.glb")
        bad(lambda: result.save_glb(out), "STDGEN_STATUS_IO", out)
        # Refused on the Python side, in the same form.
        bad(lambda: result.copy_layer(0, frame="blender"), inv, "'blender'")
        bad(lambda: result.copy_layer(0, winding="left"), inv, "'left'")
        bad(lambda: result.copy_layer(0, attributes=("tangents",)), inv, "'tangents'")
        bad(lambda: result.layer("tail"), inv, "'tail'")
        bad(lambda: result.layer(-1), inv, "-1")
    bad(lambda: ctx.generate_reference(grid=(-3, 32, 48)), inv, "-3")
    bad(lambda: ctx.generate_reference(grid=(32, 48)), inv, "(32, 48)")
    bad(lambda: ctx.generate_reference(grid=GRID, layers=["tail"]), inv, "'tail'")
    with ctx.submit_reference(grid=GRID) as job:
        bad(lambda: job.wait(-5), inv, "-5")
    with pytest.raises(TypeError):
        stdgen.Result()


def test_save_glb_writes_a_valid_glb(ctx, tmp_path):
    path = tmp_path / "character.glb"
    with ctx.generate_reference(grid=GRID) as result:
        result.save_glb(path)
        counts = {layer.name: layer.vertex_count for layer in result.layers()}
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    json_len, json_type = struct.unpack_from("<II", data, 12)
    assert json_type == 0x4E4F534A and json_len % 4 == 0
    doc = json.loads(data[20 : 20 + json_len])
    bin_len, bin_type = struct.unpack_from("<II", data, 20 + json_len)
    assert bin_type == 0x004E4942 and 28 + json_len + bin_len == len(data)
    meshes = {m["name"]: m for m in doc["meshes"]}
    assert set(meshes) == set(counts)
    for name, mesh in meshes.items():
        accessor = doc["accessors"][mesh["primitives"][0]["attributes"]["POSITION"]]
        assert accessor["count"] == counts[name]


def test_devices_and_versions():
    assert stdgen.abi_version() == 2
    assert stdgen.version() >= (0, 1, 0)
    devs = stdgen.devices()
    assert devs and any(d.usable for d in devs)
    assert all(d.name for d in devs)


def test_model_from_the_tiny_checkpoint_on_a_job_from_six_views(ctx, tmp_path):
    # The repository's tiny S-LRM (tests/data/golden/slrm_tiny), converted by the CLI built next to the library.
    import os
    import subprocess

    repo = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
    golden = os.path.join(repo, "tests", "data", "golden", "slrm_tiny")
    cli = os.path.join(os.path.dirname(stdgen.library_path), "stdgen")
    weights = str(tmp_path / "tiny.safetensors")
    run = subprocess.run(
        [cli, "convert", "--config", os.path.join(golden, "config.json"), os.path.join(golden, "weights.pth"), weights],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    rng = np.random.default_rng(7)
    # Odd sizes, RGB and RGBA mixed: the library composites and resizes each view.
    views = [rng.integers(0, 256, (37, 29, 3 + (i % 2)), dtype=np.uint8) for i in range(6)]
    with ctx.load_model(weights) as model:
        bad(lambda: ctx.submit_images(model, views[:5], grid=(16, 16, 24)), "STDGEN_STATUS_INVALID_ARGUMENT", "5")
        bad(lambda: ctx.submit_images(model, views[:5] + [views[5].astype(np.float32)]), "STDGEN_STATUS_INVALID_ARGUMENT",
            "views[5]", "float32")
        with ctx.submit_images(model, views, grid=(16, 16, 24)) as job:
            del views  # the job copied the pixels at submission
            gc.collect()
            assert job.wait(120_000), "the job did not finish in 120 s"
            with job.take_result() as result:
                layers = result.layers()
    assert [layer.name for layer in layers] == ["body", "cloth", "hair"]
    assert any(not layer.empty for layer in layers)
    for layer in layers:
        assert layer.empty == (layer.vertex_count == 0), layer
        if layer.empty:
            assert layer.positions.shape == (0, 3) and layer.indices.shape == (0, 3)
        else:
            assert_layer_consistent(layer)


def test_progress_callback_reports_stages_in_order_and_can_cancel(ctx):
    import threading

    calls = []
    with ctx.generate_reference(grid=GRID, progress=lambda s, f: calls.append((s, f))) as result:
        assert len(result) == 3
    assert calls and calls[-1] == (4, 1.0), calls[-3:]
    stages = [s for s, _ in calls]
    assert stages == sorted(stages) and set(stages) <= {2, 3, 4}, stages  # no network for the reference
    assert all(0 <= f <= 1 for _, f in calls)

    # On a job the callback runs on the job's thread; a true return cancels.
    threads = set()

    def stop_at_the_field(stage, fraction):
        threads.add(threading.get_ident())
        return stage >= 3

    with ctx.submit_reference(grid=GRID, progress=stop_at_the_field) as job:
        assert job.wait(60_000)
        assert job.poll().state == "cancelled"
        with pytest.raises(stdgen.StdgenError) as e:
            job.take_result()
        assert e.value.status_name == "STDGEN_STATUS_CANCELLED"
    assert threads and threading.get_ident() not in threads

    # An exception in the callback cancels and is raised by the call.
    def broken(stage, fraction):
        raise KeyError("from the progress callback")

    with pytest.raises(KeyError, match="from the progress callback"):
        ctx.generate_reference(grid=GRID, progress=broken)
    with ctx.submit_reference(grid=GRID, progress=broken) as job:
        job.wait()
        with pytest.raises(KeyError, match="from the progress callback"):
            job.take_result()
    bad(lambda: ctx.generate_reference(grid=GRID, progress=5), "STDGEN_STATUS_INVALID_ARGUMENT", "5")


def test_log_callback_receives_library_messages():
    # The warning check of conftest.py relies on this path: show that messages do arrive through it, and
    # that with STDGEN_VALIDATION=1 (as bindings/run.sh runs) the validation layer is really on.
    import os

    from conftest import _log

    seen = []
    stdgen.set_log_callback(lambda level, message: seen.append((level, message)), max_level=4)
    try:
        stdgen.Context().close()
    finally:
        stdgen.set_log_callback(_log, max_level=2)
    assert all(1 <= level <= 4 and isinstance(m, str) for level, m in seen)
    using = [m for level, m in seen if level == 3 and m.startswith("using device")]
    assert using, f"no 'using device' message at the info level: {seen}"
    if os.environ.get("STDGEN_VALIDATION") == "1":
        assert "with validation" in using[0], using[0]
    bad(lambda: stdgen.set_log_callback(print, max_level=9), "STDGEN_STATUS_INVALID_ARGUMENT", "9")


def test_a_missing_library_is_named_at_import(tmp_path):
    import os
    import subprocess
    import sys

    missing = str(tmp_path / "libstdgen-missing.so")
    env = dict(os.environ, STDGEN_LIBRARY=missing)
    run = subprocess.run([sys.executable, "-c", "import stdgen"], env=env, capture_output=True, text=True)
    assert run.returncode != 0
    assert "ImportError" in run.stderr and f"STDGEN_LIBRARY={missing!r} is not a file" in run.stderr, run.stderr


def test_face_slot_eye_mask_face_input_and_set_face_layers(ctx):
    # A textured body at a small grid (the face chart needs textures); the face found classically.
    with ctx.generate_reference(grid=(64, 64, 96), layers=["body"], texture_size=512) as result:
        by_kind = {t.kind: t for t in result.textures()}
        mask = by_kind[stdgen.TEXTURE_EYE_MASK]
        assert mask.pixels.shape == (512, 512) and mask.pixels.dtype == np.uint8
        assert mask.color_space == stdgen.lib.STDGEN_COLOR_SPACE_LINEAR
        assert set(np.unique(mask.pixels)) <= {0, 255} and (mask.pixels == 255).sum() > 20
        fi = result.face_input()
        assert fi.eyes_found and fi.crop.shape == (fi.height, fi.width, 4)
        assert np.array_equal(fi.crop[..., 3] == 255, fi.classes != 255)
        np.testing.assert_allclose(fi.crop_to_uv @ [0.5, 0.5, 1.0],
                                   [(fi.crop_x + 0.5) / 512, (fi.crop_y + 0.5) / 512], atol=1e-6)
        ys, xs = slice(fi.crop_y, fi.crop_y + fi.height), slice(fi.crop_x, fi.crop_x + fi.width)
        # The eye mask lies inside the crop.
        outside = mask.pixels.copy()
        outside[ys, xs] = 0
        assert not outside.any()
        brow_lash = np.array(by_kind[stdgen.TEXTURE_BROW_LASH].pixels[ys, xs])
        iris = np.array(by_kind[stdgen.TEXTURE_IRIS].pixels[ys, xs])
        base_skin = np.array(by_kind[stdgen.TEXTURE_BASE_COLOR].pixels[ys, xs])
        old_mask = np.array(mask.pixels)
        # Bad input: named errors, nothing changes.
        with pytest.raises(stdgen.StdgenError, match="desc.iris"):
            result.set_face_layers(brow_lash, base_skin, iris[:, :-1])
        with pytest.raises(stdgen.StdgenError, match="no opaque pixel"):
            result.set_face_layers(brow_lash, base_skin, np.zeros_like(iris))
        with pytest.raises(stdgen.StdgenError, match="face layer iris"):
            result.set_face_layers(brow_lash, base_skin, iris[..., :3])
        assert result.texture_count == len(by_kind)
        np.testing.assert_array_equal(result.texture(len(by_kind) - 1).pixels, old_mask)
        # The decomposition's own layers back: the same eye mask; an iris moved 3 texels right shows in
        # the new iris texture, and the old array still reads the old one.
        result.set_face_layers(brow_lash, base_skin, iris)
        new = {t.kind: t for t in result.textures()}
        np.testing.assert_array_equal(new[stdgen.TEXTURE_EYE_MASK].pixels, old_mask)
        moved = np.zeros_like(iris)
        moved[:, 3:] = iris[:, :-3]
        result.set_face_layers(brow_lash, base_skin, moved)
        now = {t.kind: t for t in result.textures()}
        np.testing.assert_array_equal(now[stdgen.TEXTURE_IRIS].pixels[ys, xs], moved)
        np.testing.assert_array_equal(by_kind[stdgen.TEXTURE_IRIS].pixels[ys, xs], iris)
    with ctx.generate_reference(grid=(32, 32, 48), layers=["body"]) as plain:
        with pytest.raises(stdgen.StdgenError, match="no textures"):
            plain.face_input()
