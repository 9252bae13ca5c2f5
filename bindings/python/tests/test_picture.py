"""A layered character from one picture through the Python bindings, on the repository's tiny golden
pipelines (tests/data/golden/mv_tiny, canon_tiny and the tiny S-LRM, random weights), converted in the
module's setup by the `stdgen` CLI built next to the library. One denoising step per pipeline at the
smallest size (64 x 64) and one cancelled run keep the module under a minute on lavapipe (a tiny
multi-view UNet forward alone is ~10 s there, see BENCHMARKS.md)."""

import json
import os
import shutil
import struct
import subprocess

import numpy as np
import pytest

import stdgen

REPO = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
GOLDEN = os.path.join(REPO, "tests", "data", "golden")
# The smallest size both pipelines take (multiples of 64; latents 8 x 8); the released sizes would take hours.
SIZE = (64, 64)
GRID = (16, 16, 24)


def read_safetensors(path, name):
    """One float32 tensor of a safetensors file (8-byte header length, JSON header, raw data)."""
    with open(path, "rb") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        header = json.loads(f.read(n))
        t = header[name]
        assert t["dtype"] == "F32", t
        start, end = t["data_offsets"]
        f.seek(8 + n + start)
        return np.frombuffer(f.read(end - start), dtype="<f4").reshape(t["shape"])


def write_safetensors(path, tensors):
    """Float32 ``{name: array}`` as a safetensors file."""
    header, blobs, offset = {}, [], 0
    for name, a in tensors.items():
        b = np.ascontiguousarray(a, dtype="<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [offset, offset + len(b)]}
        blobs.append(b)
        offset += len(b)
    h = json.dumps(header).encode()
    h += b" " * (-len(h) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))


def cli(*args):
    exe = os.path.join(os.path.dirname(stdgen.library_path), "stdgen")
    run = subprocess.run([exe, *args], capture_output=True, text=True)
    assert run.returncode == 0, f"stdgen {' '.join(args)}: {run.stderr}"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Paths of the converted tiny pipelines and S-LRM: (canonicalize folder, multi-view folder, S-LRM)."""
    d = tmp_path_factory.mktemp("picture")
    # mv_tiny as released lacks stdgen's prompt embeddings file: write it from the golden case's prompt
    # stand-ins (the normal branch's six rows, then the colour branch's), as tests/support/diffusion.rs does.
    mv_src = d / "mv_src"
    shutil.copytree(os.path.join(GOLDEN, "mv_tiny"), mv_src, ignore=shutil.ignore_patterns("*.bin"))
    prompts = read_safetensors(os.path.join(GOLDEN, "mv_tiny", "case.safetensors"), "pipe_prompt_embeds")
    half = prompts.shape[0] // 2
    write_safetensors(mv_src / "prompt_embeds.safetensors",
                      {"normal_embeds": prompts[:half], "clr_embeds": prompts[half:]})
    cli("convert", "--stage", "multiview", str(mv_src), str(d / "mv"))
    cli("convert", "--stage", "canonicalize", os.path.join(GOLDEN, "canon_tiny"), str(d / "canon"))
    slrm = os.path.join(GOLDEN, "slrm_tiny")
    cli("convert", "--config", os.path.join(slrm, "config.json"), os.path.join(slrm, "weights.pth"),
        str(d / "slrm.safetensors"))
    return str(d / "canon"), str(d / "mv"), str(d / "slrm.safetensors")


@pytest.fixture(scope="module")
def pipelines(ctx, tiny):
    canon_dir, mv_dir, slrm = tiny
    with ctx.load_model(slrm) as model, \
            stdgen.DiffusionModel(ctx, canon_dir, "canonicalize") as canon, \
            ctx.load_diffusion(mv_dir, "multiview", precision="float16") as mv:
        yield model, canon, mv


@pytest.fixture(scope="module")
def picture():
    """The golden canonicalization input (128 x 64) on a transparent border: 150 x 80 RGBA."""
    img = read_safetensors(os.path.join(GOLDEN, "canon_tiny", "case.safetensors"), "image")[0]
    px = np.zeros((150, 80, 4), dtype=np.uint8)
    px[9:137, 8:72, :3] = np.round(np.transpose(img, (1, 2, 0)) * 255).astype(np.uint8)
    px[9:137, 8:72, 3] = 255
    return px


def generate(ctx, pipelines, picture, steps=1, progress=None, canonicalize=True, **kw):
    model, canon, mv = pipelines
    kw.setdefault("canonicalize_size", SIZE)
    kw.setdefault("multiview_size", SIZE)
    return ctx.generate_from_picture(model, mv, picture, canonicalize=canon if canonicalize else None,
                                     steps=steps, seed=11, grid=GRID, layers=["body"], progress=progress, **kw)


def bad(call, status_name, *fragments):
    with pytest.raises(stdgen.StdgenError) as e:
        call()
    assert e.value.status_name == status_name, e.value
    assert str(e.value).startswith(status_name + ": ")
    for f in fragments:
        assert f in e.value.message, (f, e.value.message)


def assert_image(a, shape, what):
    assert isinstance(a, np.ndarray) and a.dtype == np.uint8 and a.shape == shape, (what, a.dtype, a.shape)
    assert a.flags.writeable and a.flags.c_contiguous, what
    assert (a[..., 3] == 255).all(), f"{what}: not opaque"
    rgb = a[..., :3]
    assert rgb.min() != rgb.max(), f"{what}: constant ({rgb.min()})"


def test_a_character_from_one_picture_with_its_intermediate_images(ctx, pipelines, picture):
    calls = []
    with generate(ctx, pipelines, picture, progress=lambda s, f: calls.append((s, f))) as result:
        # One canonicalization step, one multi-view step, then the network and extraction, in order.
        assert calls[:2] == [(stdgen.Stage.CANONICALIZE, 1.0), (stdgen.Stage.MULTIVIEW, 1.0)], calls[:4]
        assert [s.name for s, _ in calls[:2]] == ["CANONICALIZE", "MULTIVIEW"]
        stages = [s for s, _ in calls]
        assert all(isinstance(s, stdgen.Stage) for s in stages), stages
        assert stages == sorted(stages, key=[5, 6, 1, 2, 3, 4].index), stages
        assert stdgen.Stage.NETWORK in stages and calls[-1] == (stdgen.Stage.EXTRACT, 1.0), calls[-3:]

        assert [layer.name for layer in result.layers()] == ["body"]
        body = result.layer(0)
        assert body.empty == (body.vertex_count == 0)
        if not body.empty:
            assert body.positions.shape == (body.vertex_count, 3) and np.isfinite(body.positions).all()
            assert int(body.indices.max()) < body.vertex_count

        images = result.picture_images()
        assert len(images.normals) == 6 and len(images.colors) == 6
        assert_image(images.apose, SIZE + (4,), "apose")
        for i in range(6):
            assert_image(images.normals[i], SIZE + (4,), f"normal view {i}")
            assert_image(images.colors[i], SIZE + (4,), f"colour view {i}")
        # One image by name is the same copy; the normal and colour branches differ.
        np.testing.assert_array_equal(result.picture_image("color", 5), images.colors[5])
        assert not np.array_equal(images.normals[0], images.colors[0])
        bad(lambda: result.picture_image("color", 6), "STDGEN_STATUS_INVALID_ARGUMENT", "index = 6")
        bad(lambda: result.picture_image("apose", 1), "STDGEN_STATUS_INVALID_ARGUMENT", "index = 1")
        bad(lambda: result.picture_image("depth"), "STDGEN_STATUS_INVALID_ARGUMENT", "'depth'")
        bad(lambda: result.picture_image("normal", -1), "STDGEN_STATUS_INVALID_ARGUMENT", "-1")
    # Copied out: the arrays outlive the result.
    assert_image(images.colors[0], SIZE + (4,), "colour view 0 after close")

    with ctx.generate_reference(grid=GRID) as reference:
        bad(lambda: reference.picture_image("apose"), "STDGEN_STATUS_INVALID_ARGUMENT",
            "not generated from a picture")


def test_a_job_from_one_picture_copies_it_and_keeps_the_images(ctx, pipelines, picture):
    model, canon, mv = pipelines
    calls = []
    pixels = picture.copy()
    job = ctx.submit_picture(model, mv, pixels, canonicalize=canon, steps=1, seed=11, canonicalize_size=SIZE,
                             multiview_size=SIZE, grid=GRID, layers=["body"],
                             progress=lambda s, f: calls.append((s, f)))
    pixels[:] = 0  # copied at submit: overwriting it changes nothing
    with job:
        assert job.wait()
        p = job.poll()
        assert p.state == "done" and p.status == 0, p
        with job.take_result() as result:
            images = result.picture_images()
    assert calls[:2] == [(stdgen.Stage.CANONICALIZE, 1.0), (stdgen.Stage.MULTIVIEW, 1.0)], calls[:4]
    assert_image(images.apose, SIZE + (4,), "job apose")
    assert_image(images.colors[5], SIZE + (4,), "job colour view 5")
    # The job read its own copy: the blocking call on the unchanged picture gives the same views.
    with generate(ctx, pipelines, picture) as sync:
        np.testing.assert_array_equal(sync.picture_image("color", 5), images.colors[5])
    # Refused at submit, nothing started: the pipelines swapped.
    bad(lambda: ctx.submit_picture(model, canon, picture, canonicalize=mv, steps=1), "STDGEN_STATUS_INVALID_ARGUMENT",
        "multiview is a canonicalization pipeline")
    # Cancelled before its first step ends: CANCELLED from take_result.
    with ctx.submit_picture(model, mv, picture, canonicalize=canon, steps=3, canonicalize_size=SIZE,
                            multiview_size=SIZE, grid=GRID, layers=["body"]) as job:
        job.cancel()
        assert job.wait()
        bad(job.take_result, "STDGEN_STATUS_CANCELLED")


def test_cancel_from_the_progress_callback(ctx, pipelines, picture):
    calls = []

    def stop_at_once(stage, fraction):
        calls.append((stage, fraction))
        return True

    # Cancelled after the first canonicalization step: no multi-view step runs.
    bad(lambda: generate(ctx, pipelines, picture, steps=2, progress=stop_at_once), "STDGEN_STATUS_CANCELLED")
    assert calls == [(stdgen.Stage.CANONICALIZE, 0.5)], calls


def test_bad_input_raises_with_the_librarys_message(ctx, pipelines, picture, tiny, tmp_path):
    canon_dir, mv_dir, _ = tiny
    model, canon, mv = pipelines
    inv = "STDGEN_STATUS_INVALID_ARGUMENT"
    # The wrong kind for the folder: the loader names the folder and what it lacks; a missing folder is named.
    bad(lambda: stdgen.DiffusionModel(ctx, canon_dir, "multiview"), inv,
        f"multi-view pipeline folder {canon_dir}: missing component")
    bad(lambda: ctx.load_diffusion(mv_dir, "canonicalize"), inv,
        f"canonicalization pipeline folder {mv_dir}: missing component")
    missing = str(tmp_path / "no-such-pipeline")
    bad(lambda: ctx.load_diffusion(missing, "multiview"), inv, missing, "does not exist")
    bad(lambda: ctx.load_diffusion(mv_dir, "depth"), inv, "kind = 'depth'")
    bad(lambda: ctx.load_diffusion(mv_dir, "multiview", precision="half"), inv, "precision = 'half'")
    with ctx.load_diffusion(mv_dir, "multiview", precision="float32") as wide:
        assert wide.precision == "float32"
    # A picture of size 0, and one that is not an image.
    bad(lambda: generate(ctx, pipelines, np.zeros((0, 0, 4), np.uint8)), inv, "zero size (0x0)")
    bad(lambda: generate(ctx, pipelines, np.zeros((0, 7, 3), np.uint8), canonicalize=False), inv, "7x0")
    bad(lambda: generate(ctx, pipelines, picture.astype(np.float32)), inv, "picture", "float32")
    # Swapped pipelines, absurd settings: refused before any step runs.
    calls = []
    bad(lambda: ctx.generate_from_picture(model, canon, picture, canonicalize=mv, steps=1,
                                          progress=lambda s, f: calls.append(s)),
        inv, "multiview is a canonicalization pipeline")
    bad(lambda: generate(ctx, pipelines, picture, steps=5000, progress=lambda s, f: calls.append(s)), inv,
        "steps is 5000")
    bad(lambda: generate(ctx, pipelines, picture, steps=1, multiview_size=(100, 64)), inv, "100x64")
    assert calls == [], "refused runs reported progress"
    bad(lambda: generate(ctx, pipelines, picture, steps=-1), inv, "steps = -1")
    bad(lambda: generate(ctx, pipelines, picture, multiview_size=(128,)), inv, "multiview_size")
    bad(lambda: ctx.generate_from_picture(model, canon_dir, picture), inv, "multiview = ")
    bad(lambda: ctx.generate_from_picture(mv, mv, picture), inv, "model = ")
    canon_closed = ctx.load_diffusion(canon_dir, "canonicalize")
    canon_closed.close()
    with pytest.raises(ValueError, match="DiffusionModel is closed"):
        ctx.generate_from_picture(model, mv, picture, canonicalize=canon_closed)
