#!/usr/bin/env python3
"""Hostile-input regression sweep of the grainbreak CLI (issue 16).

Crafts broken, absurd and adversarial inputs (TIFF, NRRD, NIfTI, raw, STL/PLY/OBJ,
CSV, TOML, flags, output-equals-input) plus valid controls, runs the CLI on each one and
classifies every run:

  clean-error      non-zero exit (no signal), an stderr line starting with `error:`,
                   no `panicked at`
  panic            `panicked at` in stderr (exit 101)
  abort            killed by a signal, or "memory allocation of" / "capacity overflow"
                   in stderr
  hang             still running after --timeout seconds (process group killed)
  ok-expected      exit 0 on a case marked `ok` (or `any`)
  silent-accept    exit 0 on a case marked `fail`
  destroyed-input  an input file's SHA-256 or existence changed during the run
  unclear-error    non-zero exit without an `error:` line and without a panic
  control-failed   a case marked `ok` (a valid control) exited non-zero cleanly

Python 3 standard library only.  Usage:

  python3 bench/hostile/sweep.py --bin target/release/grainbreak \
      [--timeout 60] [--jobs 2] [--filter SUBSTRING] [--out bench/out/hostile]

Exit status: 0 when every run is clean-error or ok-expected (and `any` cases are either),
1 when any run is panic / abort / hang / silent-accept / destroyed-input / unclear-error /
control-failed, 2 on a setup failure.
"""

import argparse
import collections
import concurrent.futures
import csv
import gzip
import hashlib
import json
import math
import os
import random
import re
import resource
import shutil
import signal
import stat
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zlib

CLASSES = [
    "clean-error",
    "ok-expected",
    "panic",
    "abort",
    "hang",
    "silent-accept",
    "destroyed-input",
    "unclear-error",
    "control-failed",
]
BAD_CLASSES = {
    "panic",
    "abort",
    "hang",
    "silent-accept",
    "destroyed-input",
    "unclear-error",
    "control-failed",
}
FAMILIES = [
    "tiff",
    "nrrd",
    "nifti",
    "raw",
    "mesh",
    "csv",
    "toml",
    "zarr",
    "flags",
    "dataloss",
    "control",
]

GIB = 1 << 30


# --------------------------------------------------------------------------------------
# Cases


class Copy:
    """A case input copied from a seed file or folder (each case gets its own copy)."""

    def __init__(self, src):
        self.src = src


class Link:
    """A symbolic link (to a path relative to the case folder, or absolute).

    Links are not hashed themselves (an output path may be a link to an input: replacing the
    link is no loss); their targets are inputs of their own and are."""

    def __init__(self, target):
        self.target = target


class HardLink(Link):
    """A hard link to another input of the case (not hashed, as Link)."""


class Case:
    """One CLI run.

    argv: the arguments after the binary; run with the case folder as the working
    directory, so relative paths name the case's own inputs and outputs.
    files: {relative path: bytes | str | Copy | Link}; every one of them is an input and is
    hashed before and after the run.  expect: 'fail', 'ok' or 'any'.
    bad_stdout: regular expression; exit 0 with a matching stdout is a silent-accept.
    """

    def __init__(self, family, name, argv, files=None, expect="fail", timeout=None,
                 rlimit_as=True, note="", bad_stdout=None):
        assert family in FAMILIES, family
        assert expect in ("fail", "ok", "any"), expect
        self.family = family
        self.name = name
        self.argv = [str(a) for a in argv]
        self.files = dict(files or {})
        self.expect = expect
        self.timeout = timeout
        self.rlimit_as = rlimit_as
        self.note = note
        # a regular expression: an exit 0 whose stdout matches it is a silent wrong result
        # (e.g. NaN printed as a fitted value), whatever `expect` says
        self.bad_stdout = bad_stdout


def materialise(case, folder):
    os.makedirs(folder, exist_ok=True)
    for rel, content in case.files.items():
        path = os.path.join(folder, rel)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        if isinstance(content, Copy):
            if os.path.isdir(content.src):
                shutil.copytree(content.src, path)
            else:
                shutil.copyfile(content.src, path)
        elif isinstance(content, HardLink):
            os.link(os.path.join(folder, content.target), path)
        elif isinstance(content, Link):
            os.symlink(content.target, path)
        elif isinstance(content, str):
            with open(path, "w", encoding="utf-8", newline="") as f:
                f.write(content)
        else:
            with open(path, "wb") as f:
                f.write(content)


def sha256_file(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(1 << 20)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


def snapshot(case, folder):
    """{path: description} of every input: type, link target, content hash."""
    snap = {}

    def one(path, key):
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            snap[key] = "missing"
            return
        if stat.S_ISLNK(st.st_mode):
            target = os.readlink(path)
            try:
                h = sha256_file(path) if os.path.isfile(path) else "dangling-or-dir"
            except OSError as e:
                h = "unreadable:%s" % e.errno
            snap[key] = "link:%s:%s" % (target, h)
        elif stat.S_ISDIR(st.st_mode):
            # files added to an input folder are not a loss; the ones there before are checked
            snap[key] = "dir"
            for n in sorted(os.listdir(path)):
                one(os.path.join(path, n), key + "/" + n)
        elif stat.S_ISREG(st.st_mode):
            snap[key] = "file:%s" % sha256_file(path)
        else:
            snap[key] = "other:%o" % st.st_mode

    for rel in sorted(case.files):
        if not isinstance(case.files[rel], Link):
            one(os.path.join(folder, rel), rel)
    return snap


def snapshot_diff(before, after):
    """Inputs present before the run that are gone or different afterwards."""
    return [k for k in sorted(before) if after.get(k) != before[k]]


# --------------------------------------------------------------------------------------
# Running


def limits_fn(as_bytes, fsize_bytes):
    def fn():
        if as_bytes:
            resource.setrlimit(resource.RLIMIT_AS, (as_bytes, as_bytes))
        if fsize_bytes:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize_bytes, fsize_bytes))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))

    return fn


def read_limited(path, head=1 << 20, tail=1 << 16):
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            if size <= head + tail:
                data = f.read()
            else:
                data = f.read(head) + b"\n...\n"
                f.seek(size - tail)
                data += f.read()
        return data.decode("utf-8", "replace")
    except OSError:
        return ""


def first_line(text):
    for line in text.splitlines():
        line = line.strip()
        if line:
            return line[:300]
    return ""


def classify(case, rc, timed_out, stderr, changed, stdout=""):
    if changed:
        return "destroyed-input"
    if timed_out:
        return "hang"
    if (rc is not None and rc < 0) or "memory allocation of" in stderr \
            or "capacity overflow" in stderr:
        return "abort"
    if "panicked at" in stderr:
        return "panic"
    if rc == 0:
        if case.bad_stdout and re.search(case.bad_stdout, stdout):
            return "silent-accept"
        return "silent-accept" if case.expect == "fail" else "ok-expected"
    has_error = any(l.startswith("error:") for l in stderr.splitlines())
    if not has_error:
        return "unclear-error"
    if case.expect == "ok":
        return "control-failed"
    return "clean-error"


def run_case(case, args, workroot):
    folder = os.path.join(workroot, "cases", case.family, case.name)
    if os.path.exists(folder):
        shutil.rmtree(folder)
    materialise(case, folder)
    before = snapshot(case, folder)
    out_path = os.path.join(folder, ".stdout")
    err_path = os.path.join(folder, ".stderr")
    timeout = case.timeout or args.timeout
    as_bytes = args.rlimit_as_mib * (1 << 20) if (case.rlimit_as and args.rlimit_as_mib) else 0
    fsize = args.rlimit_fsize_mib * (1 << 20) if args.rlimit_fsize_mib else 0
    env = dict(os.environ)
    env.setdefault("RUST_BACKTRACE", "0")
    env["NO_COLOR"] = "1"
    t0 = time.monotonic()
    timed_out = False
    with open(out_path, "wb") as fo, open(err_path, "wb") as fe:
        argv = [folder + a[3:] if a.startswith("ABS/") else a for a in case.argv]
        proc = subprocess.Popen(
            [args.bin] + argv,
            cwd=folder,
            stdin=subprocess.DEVNULL,
            stdout=fo,
            stderr=fe,
            env=env,
            start_new_session=True,
            preexec_fn=limits_fn(as_bytes, fsize),
        )
        try:
            rc = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            timed_out = True
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            rc = proc.wait()
    seconds = time.monotonic() - t0
    stderr = read_limited(err_path)
    stdout = read_limited(out_path)
    after = snapshot(case, folder)
    changed = snapshot_diff(before, after)
    cls = classify(case, rc, timed_out, stderr, changed, stdout)
    line = first_line(stderr)
    if cls == "silent-accept" and case.bad_stdout and re.search(case.bad_stdout, stdout):
        m = re.search(case.bad_stdout, stdout)
        line = "stdout has %r | %s" % (m.group(0)[:60], line)
    if cls == "destroyed-input":
        line = "changed: %s | %s" % (",".join(changed), line)
    elif cls == "hang":
        line = "timeout after %.0f s | %s" % (timeout, line)
    elif rc is not None and rc < 0 and not line:
        try:
            line = "killed by %s" % signal.Signals(-rc).name
        except ValueError:
            line = "killed by signal %d" % -rc
    if not args.keep and cls not in BAD_CLASSES:
        shutil.rmtree(folder, ignore_errors=True)
    return {
        "family": case.family,
        "case": case.name,
        "class": cls,
        "rc": "" if rc is None else rc,
        "seconds": round(seconds, 3),
        "stderr": line,
        "expect": case.expect,
        "argv": " ".join(shlex_quote(a) for a in case.argv),
    }


def shlex_quote(s):
    import shlex

    if len(s) > 120:
        s = s[:100] + "...(%d chars)" % len(s)
    s = s.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    return shlex.quote(s).replace("\n", "\\n")


# --------------------------------------------------------------------------------------
# Meshes (written here: STL ascii/binary, PLY ascii/binary, OBJ)


def cube_mesh(size=1.0, origin=(0.0, 0.0, 0.0)):
    ox, oy, oz = origin
    v = [(ox + size * x, oy + size * y, oz + size * z)
         for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    # vertex index = 4x + 2y + z; outward-oriented triangles
    f = [
        (0, 1, 3), (0, 3, 2),  # x = 0
        (4, 6, 7), (4, 7, 5),  # x = 1
        (0, 4, 5), (0, 5, 1),  # y = 0
        (2, 3, 7), (2, 7, 6),  # y = 1
        (0, 2, 6), (0, 6, 4),  # z = 0
        (1, 5, 7), (1, 7, 3),  # z = 1
    ]
    return v, f


def icosphere(radius=0.5, level=2, centre=(0.0, 0.0, 0.0)):
    t = (1.0 + 5 ** 0.5) / 2.0
    verts = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
             (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9),
             (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2),
             (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
             (8, 6, 7), (9, 8, 1)]

    def norm(p):
        n = math.sqrt(p[0] ** 2 + p[1] ** 2 + p[2] ** 2)
        return (p[0] / n, p[1] / n, p[2] / n)

    verts = [norm(p) for p in verts]
    for _ in range(level):
        cache = {}
        nf = []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                pa, pb = verts[a], verts[b]
                verts.append(norm(((pa[0] + pb[0]) / 2, (pa[1] + pb[1]) / 2,
                                   (pa[2] + pb[2]) / 2)))
                cache[key] = len(verts) - 1
            return cache[key]

        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = nf
    cx, cy, cz = centre
    verts = [(cx + radius * x, cy + radius * y, cz + radius * z) for x, y, z in verts]
    return verts, faces


def fnum(x):
    if isinstance(x, str):
        return x
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


def tri_normal(a, b, c):
    try:
        u = [b[i] - a[i] for i in range(3)]
        w = [c[i] - a[i] for i in range(3)]
        n = (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])
        l = math.sqrt(sum(x * x for x in n))
        return tuple(x / l for x in n) if l > 0 and math.isfinite(l) else (0.0, 0.0, 0.0)
    except (OverflowError, ValueError):
        return (0.0, 0.0, 0.0)


def stl_ascii(v, f):
    out = ["solid hostile"]
    for a, b, c in f:
        n = tri_normal(v[a], v[b], v[c])
        out.append("  facet normal %s %s %s" % tuple(fnum(x) for x in n))
        out.append("    outer loop")
        for i in (a, b, c):
            out.append("      vertex %s %s %s" % tuple(fnum(x) for x in v[i]))
        out.append("    endloop")
        out.append("  endfacet")
    out.append("endsolid hostile")
    return ("\n".join(out) + "\n").encode()


def stl_binary(v, f, declared=None):
    b = bytearray(b"hostile binary stl".ljust(80, b" "))
    b += struct.pack("<I", len(f) if declared is None else declared)
    for a, bb, c in f:
        n = tri_normal(v[a], v[bb], v[c])
        b += struct.pack("<12fH", *n, *v[a], *v[bb], *v[c], 0)
    return bytes(b)


def ply_ascii(v, f, declared_vertices=None, declared_faces=None):
    nv = len(v) if declared_vertices is None else declared_vertices
    nf = len(f) if declared_faces is None else declared_faces
    h = ("ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nproperty float y\n"
         "property float z\nelement face %d\nproperty list uchar int vertex_indices\n"
         "end_header\n" % (nv, nf))
    body = "".join("%s %s %s\n" % tuple(fnum(x) for x in p) for p in v)
    body += "".join("3 %d %d %d\n" % t for t in f)
    return (h + body).encode()


def ply_binary(v, f, declared_vertices=None, declared_faces=None):
    nv = len(v) if declared_vertices is None else declared_vertices
    nf = len(f) if declared_faces is None else declared_faces
    h = ("ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty float x\n"
         "property float y\nproperty float z\nelement face %d\n"
         "property list uchar int vertex_indices\nend_header\n" % (nv, nf)).encode()
    body = b"".join(struct.pack("<3f", *p) for p in v)
    body += b"".join(struct.pack("<B3i", 3, *t) for t in f)
    return h + body


def obj_text(v, f, one_based=True):
    out = ["# hostile obj"]
    out += ["v %s %s %s" % tuple(fnum(x) for x in p) for p in v]
    k = 1 if one_based else 0
    out += ["f %d %d %d" % (a + k, b + k, c + k) for a, b, c in f]
    return ("\n".join(out) + "\n").encode()


MESH_WRITERS = {
    "stl": stl_ascii,
    "bstl": stl_binary,
    "ply": ply_ascii,
    "bply": ply_binary,
    "obj": obj_text,
}
MESH_EXT = {"stl": ".stl", "bstl": ".stl", "ply": ".ply", "bply": ".ply", "obj": ".obj"}


# --------------------------------------------------------------------------------------
# TIFF (written here, baseline uncompressed strips unless told otherwise)

TIFF_TYPES = {1: "B", 2: "s", 3: "H", 4: "I", 5: "II", 11: "f", 12: "d", 16: "Q"}
TIFF_SIZE = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 11: 4, 12: 8, 16: 8}


def imagej_desc(n, spacing="20", unit="micron", extra=""):
    return "ImageJ=1.11a\nimages=%d\nslices=%d\nunit=%s\nspacing=%s\nloop=false\n%s" % (
        n, n, unit, spacing, extra)


def tiff_stack(w, h, pages, bps=8, sfmt=1, data=None, desc=None, bo="<", overrides=None,
               page_overrides=None, compression=1, xres=(1, 20), resunit=1):
    """A multi-page TIFF.  data: list of per-page bytes (default zeros, or a ramp).

    overrides: {tag: (type, values) or None} applied to every page (None removes the tag);
    page_overrides: {page: {tag: ...}}.  Values of type 5 are (num, den) pairs.
    """
    if data is None:
        nbytes = max(0, w * h * max(bps, 1) // 8)
        data = [bytes((i * 7 + p) & 0xFF for i in range(nbytes)) for p in range(pages)]
    out = bytearray(b"II*\x00" if bo == "<" else b"MM\x00*")
    out += b"\0\0\0\0"
    blobs = []
    desc_off = None
    if desc is not None:
        desc_b = desc.encode() + b"\0"
        desc_off = len(out)
        out += desc_b
        if len(out) % 2:
            out += b"\0"
    offsets = []
    for d in data:
        offsets.append(len(out))
        out += d
        if len(out) % 2:
            out += b"\0"
    ifd_offsets = []
    # IFDs follow the data; each IFD's out-of-line values follow it.
    for p in range(pages):
        d = data[p] if p < len(data) else b""
        tags = {
            256: (4, [w]),
            257: (4, [h]),
            258: (3, [bps]),
            259: (3, [compression]),
            262: (3, [1]),
            273: (4, [offsets[p] if p < len(offsets) else 8]),
            277: (3, [1]),
            278: (4, [h]),
            279: (4, [len(d)]),
            282: (5, [xres]),
            283: (5, [xres]),
            296: (3, [resunit]),
            339: (3, [sfmt]),
        }
        if p == 0 and desc is not None:
            tags[270] = ("desc", desc_off, len(desc.encode()) + 1)
        for src in (overrides or {}), (page_overrides or {}).get(p, {}):
            for k, v in src.items():
                if v is None:
                    tags.pop(k, None)
                else:
                    tags[k] = v
        ifd_at = len(out)
        ifd_offsets.append(ifd_at)
        n = len(tags)
        extra_at = ifd_at + 2 + 12 * n + 4
        entries = bytearray()
        extra = bytearray()
        for tag in sorted(tags):
            t = tags[tag]
            if t[0] == "desc":
                entries += struct.pack(bo + "HHII", tag, 2, t[2], t[1])
                continue
            typ, vals = t
            if typ == 5:
                payload = b"".join(struct.pack(bo + "II", a, b) for a, b in vals)
                count = len(vals)
            elif typ == 2:
                payload = vals if isinstance(vals, bytes) else str(vals).encode() + b"\0"
                count = len(payload)
            else:
                payload = b"".join(struct.pack(bo + TIFF_TYPES[typ], v) for v in vals)
                count = len(vals)
            if len(payload) <= 4:
                entries += struct.pack(bo + "HHI", tag, typ, count) + payload.ljust(4, b"\0")
            else:
                entries += struct.pack(bo + "HHII", tag, typ, count, extra_at + len(extra))
                extra += payload
                if len(extra) % 2:
                    extra += b"\0"
        out += struct.pack(bo + "H", n) + entries + b"\0\0\0\0" + extra
    # chain
    struct.pack_into(bo + "I", out, 4, ifd_offsets[0] if ifd_offsets else 0)
    for i, at in enumerate(ifd_offsets):
        n = struct.unpack_from(bo + "H", out, at)[0]
        nxt = ifd_offsets[i + 1] if i + 1 < len(ifd_offsets) else 0
        struct.pack_into(bo + "I", out, at + 2 + 12 * n, nxt)
    return bytes(out)


def tiff_ifds(data):
    """Offsets of the IFDs of a little/big-endian classic TIFF (follows the chain, 1000 max)."""
    bo = "<" if data[:2] == b"II" else ">"
    off = struct.unpack_from(bo + "I", data, 4)[0]
    res = []
    seen = set()
    while off and off + 2 <= len(data) and off not in seen and len(res) < 1000:
        seen.add(off)
        n = struct.unpack_from(bo + "H", data, off)[0]
        res.append((off, n))
        if off + 2 + 12 * n + 4 > len(data):
            break
        off = struct.unpack_from(bo + "I", data, off + 2 + 12 * n)[0]
    return bo, res


def tiff_bomb(n_pages=20000, w=2048, h=2048, strip_bytes=16, compressed=None):
    """n_pages IFDs of w x h 8-bit, all pointing at the same strip."""
    bo = "<"
    strip = compressed if compressed is not None else bytes(16)
    out = bytearray(b"II*\x00\0\0\0\0")
    strip_off = len(out)
    out += strip
    if len(out) % 2:
        out += b"\0"
    tags = [(256, 4, w), (257, 4, h), (258, 3, 8), (259, 3, 8 if compressed else 1),
            (262, 3, 1), (273, 4, strip_off), (277, 3, 1), (278, 4, h),
            (279, 4, len(strip) if compressed else strip_bytes)]
    size = 2 + 12 * len(tags) + 4
    first = len(out)
    for p in range(n_pages):
        at = first + p * size
        nxt = at + size if p + 1 < n_pages else 0
        out += struct.pack(bo + "H", len(tags))
        for tag, typ, v in tags:
            if typ == 3:
                out += struct.pack(bo + "HHIH2x", tag, typ, 1, v)
            else:
                out += struct.pack(bo + "HHII", tag, typ, 1, v)
        out += struct.pack(bo + "I", nxt)
    struct.pack_into(bo + "I", out, 4, first)
    return bytes(out)


# --------------------------------------------------------------------------------------
# NRRD and NIfTI


def nrrd(fields, payload=b"", magic="NRRD0004", sep="\n"):
    """fields: list of (key, value) written in order as `key: value`."""
    h = magic + sep + "".join("%s: %s%s" % (k, v, sep) for k, v in fields) + sep
    return h.encode() + payload


def nrrd_fields(sizes="48 48 16", typ="uint16", encoding="raw", spacings="0.02 0.02 0.02",
                units='"mm" "mm" "mm"', kinds=None, dimension=3, endian="little",
                drop=(), extra=()):
    f = [("type", typ), ("dimension", dimension), ("sizes", sizes)]
    if spacings is not None:
        f.append(("spacings", spacings))
    if units is not None:
        f.append(("units", units))
    if kinds is not None:
        f.append(("kinds", kinds))
    f += [("endian", endian), ("encoding", encoding)]
    f += list(extra)
    return [(k, v) for k, v in f if k not in drop]


def gz(data, level=6):
    return gzip.compress(data, compresslevel=level, mtime=0)


def flip_bit(data, pos, bit=0):
    b = bytearray(data)
    b[pos] ^= 1 << bit
    return bytes(b)


def nii_patch(base, patches, gz_out=False):
    """Patch a NIfTI-1 file: patches = [(offset, struct format, value)]."""
    b = bytearray(base)
    for off, fmt, val in patches:
        struct.pack_into("<" + fmt, b, off, *(val if isinstance(val, tuple) else (val,)))
    return gz(bytes(b)) if gz_out else bytes(b)


# --------------------------------------------------------------------------------------
# Seed files (valid inputs, made with the CLI itself and by the writers above)


def run_setup(bin_path, argv, cwd):
    p = subprocess.run([bin_path] + argv, cwd=cwd, capture_output=True, text=True, timeout=300)
    if p.returncode != 0:
        raise SystemExit("setup failed: grainbreak %s\n%s%s" % (" ".join(argv), p.stdout,
                                                                 p.stderr))
    return p.stdout


def make_seeds(bin_path, root, rng):
    s = os.path.join(root, "seed")
    os.makedirs(s)
    S = lambda *p: os.path.join(s, *p)
    run_setup(bin_path, ["phantom", "--out", "ph", "--shape", "16x48x48", "--grains", "6",
                         "--voxel-size", "20um", "--seed", "3"], s)
    for src, dst, extra in [
        ("ph/grey.tif", "grey.nrrd", []),
        ("ph/grey.tif", "grey_raw.nrrd", ["--nrrd-raw"]),
        ("ph/grey.tif", "grey.nii", []),
        ("ph/grey.tif", "grey.nii.gz", []),
        ("ph/grey.tif", "grey.raw", []),
        ("ph/grey.tif", "plain.tif", []),
        ("ph/labels.tif", "labels.nrrd", []),
        ("ph/labels.tif", "labels.nii", []),
        ("ph/labels.tif", "labels_plain.tif", []),
    ]:
        run_setup(bin_path, ["convert", src, dst] + extra, s)
    run_setup(bin_path, ["measure", "ph/labels.tif", "--out", "grains_measured.csv",
                         "--meshes", "vmeshes", "--no-fd"], s)
    os.makedirs(S("meshes"))
    v, f = icosphere(0.5, 2)
    for kind in MESH_WRITERS:
        with open(S("meshes", "ico_%s%s" % (kind, MESH_EXT[kind])), "wb") as fh:
            fh.write(MESH_WRITERS[kind](v, f))
    v, f = cube_mesh(1.0)
    for kind in MESH_WRITERS:
        with open(S("meshes", "cube_%s%s" % (kind, MESH_EXT[kind])), "wb") as fh:
            fh.write(MESH_WRITERS[kind](v, f))
    # a folder of three small grains (mm) for calibrate / study / convergence
    os.makedirs(S("g3"))
    for i, (r, kind) in enumerate([(0.5, "bstl"), (0.6, "bply"), (0.55, "obj")]):
        v, f = icosphere(r, 2 if i < 2 else 1)
        with open(S("g3", "g%d%s" % (i, MESH_EXT[kind])), "wb") as fh:
            fh.write(MESH_WRITERS[kind](v, f))
    # CSVs
    strengths = sorted(20.0 * (-math.log(1.0 - rng.random())) ** (1 / 5.0) for _ in range(30))
    with open(S("strengths.csv"), "w") as fh:
        fh.write("strength_mpa\n" + "".join("%.4f\n" % x for x in strengths))
    with open(S("lab.csv"), "w") as fh:
        fh.write("d_mm,force_n\n")
        for _ in range(12):
            d = 1.2 + 0.6 * rng.random()
            fh.write("%.4f,%.3f\n" % (d, d * d * (15 + 30 * rng.random())))
    with open(S("fit.csv"), "w") as fh:
        fh.write("x,y,g\n")
        for i in range(20):
            x = 1.0 + i * 0.1
            fh.write("%.4f,%.5f,%s\n" % (x, 2.0 * math.exp(0.7 * x) * (1 + 0.05 * rng.random()),
                                          "ab"[i % 2]))
    # crusher parameters (flat, as `calibrate` writes them) and a study configuration
    with open(S("crush.toml"), "w") as fh:
        fh.write("n_blocks = 20\nseed = 1\n")
    with open(S("study.toml"), "w") as fh:
        fh.write(STUDY_TOML)
    return s


STUDY_TOML = """[input]
meshes = "g3"
mesh_unit = "1mm"
[select]
d_min_mm = 0.0
d_max_mm = 10.0
[crush]
n_blocks = 20
"""


# --------------------------------------------------------------------------------------
# Families.  Each builder takes the context and returns a list of cases.


class Ctx:
    def __init__(self, seed_dir, rng):
        self.seed = seed_dir
        self.rng = rng
        self._cache = {}

    def p(self, *rel):
        return os.path.join(self.seed, *rel)

    def read(self, *rel):
        key = os.path.join(*rel)
        if key not in self._cache:
            with open(self.p(*rel), "rb") as f:
                self._cache[key] = f.read()
        return self._cache[key]

    def copy(self, *rel):
        return Copy(self.p(*rel))


def fam_tiff(ctx):
    C = []
    add = lambda name, data, argv=None, expect="fail", cmd="info", **kw: C.append(Case(
        "tiff", name, argv or [cmd, "x.tif"] + (["--out", "out.csv"] if cmd == "measure" else [])
        + (["out.nrrd"] if cmd == "convert" else []), {"x.tif": data}, expect, **kw))
    plain = ctx.read("plain.tif")
    deflated = ctx.read("ph", "grey.tif")
    bo, ifds = tiff_ifds(plain)
    ifd0, n0 = ifds[0]
    # truncations (10 points in the uncompressed stack, 5 in the deflate one)
    L = len(plain)
    for at in [0, 1, 4, 7, 8, 200, ifd0 + 5, L // 2, L - 100, L - 1]:
        add("trunc-plain-%d" % at, plain[:at])
    for at in [0, 7, 3000, len(deflated) // 2, len(deflated) - 1]:
        add("trunc-deflate-%d" % at, deflated[:at])
    # the same truncations through convert and segment (readers shared, writers not)
    for at in [8, L // 2, L - 1]:
        add("trunc-plain-%d-convert" % at, plain[:at], cmd="convert")
    add("trunc-plain-half-segment", plain[:L // 2],
        argv=["segment", "x.tif", "--out", "seg.tif"])
    # 40 seeded byte flips in the header and the first two IFDs; a flip may leave a valid
    # file, so clean errors and successes are both fine: what is looked for is panics,
    # aborts and hangs.
    ifd1, n1 = ifds[1]
    region = list(range(0, 8)) + list(range(ifd0, ifd0 + 2 + 12 * n0 + 4)) + \
        list(range(ifd1, ifd1 + 2 + 12 * n1 + 4))
    for i in range(40):
        b = bytearray(plain)
        pos = ctx.rng.choice(region)
        b[pos] ^= ctx.rng.randrange(1, 256)
        add("flip-%02d-at-%d" % (i, pos), bytes(b), expect="any")
    # IFD chains: self loop, cycle back to the first, none, beyond EOF, odd / inside header
    b = bytearray(plain)
    struct.pack_into(bo + "I", b, ifd0 + 2 + 12 * n0, ifd0)
    add("ifd-self-loop", bytes(b))
    b = bytearray(plain)
    last, nl = ifds[-1]
    struct.pack_into(bo + "I", b, last + 2 + 12 * nl, ifd0)
    add("ifd-cycle-last-to-first", bytes(b))
    b = bytearray(plain)
    struct.pack_into(bo + "I", b, ifd1 + 2 + 12 * n1, ifd1)
    add("ifd-second-self-loop", bytes(b))
    for name, off in [("ifd-offset-zero", 0), ("ifd-offset-past-eof", 0xFFFFFFF0),
                      ("ifd-offset-3", 3), ("ifd-offset-last-byte", L - 1)]:
        b = bytearray(plain)
        struct.pack_into(bo + "I", b, 4, off)
        add(name, bytes(b))
    b = bytearray(plain)
    struct.pack_into(bo + "H", b, ifd0, 0xFFFF)
    add("ifd-65535-entries", bytes(b))
    b = bytearray(plain)
    struct.pack_into(bo + "H", b, ifd0, 0)
    add("ifd-0-entries", bytes(b))
    # header
    add("header-bigtiff-garbage", b"II+\x00\x08\x00\x00\x00" + bytes(64))
    add("header-bigtiff-self", b"II+\x00\x08\x00\x00\x00\x10\x00\x00\x00\x00\x00\x00\x00"
        + struct.pack("<Q", 0) + bytes(32))
    add("header-bad-magic", b"II\x2b\x2b" + plain[4:])
    add("header-only", plain[:8])
    add("empty-file", b"")
    add("not-a-tiff-text", b"hello, this is not a tiff\n" * 10)
    # the 2.5 MB file declaring 84 GB: 20,000 IFDs of 2048x2048 8-bit, one 16-byte strip
    bomb = tiff_bomb()
    add("ifd-bomb-20000x2048x2048-strip16", bomb)
    add("ifd-bomb-20000x2048x2048-strip16-convert", bomb, cmd="convert")
    add("ifd-bomb-20000x2048x2048-strip16-segment", bomb,
        argv=["segment", "x.tif", "--out", "seg.tif"])
    add("ifd-bomb-20000x2048x2048-count4MiB", tiff_bomb(strip_bytes=2048 * 2048))
    add("ifd-bomb-20000x2048x2048-deflate",
        tiff_bomb(compressed=zlib.compress(bytes(2048 * 2048), 9)))
    add("ifd-bomb-200x2048x2048-strip16", tiff_bomb(n_pages=200))
    # sizes
    add("width-0", tiff_stack(0, 8, 2, data=[b"", b""]))
    add("height-0", tiff_stack(8, 0, 2, data=[b"", b""]))
    add("width-0-height-0", tiff_stack(0, 0, 1, data=[b""]))
    add("width-4294967295", tiff_stack(0xFFFFFFFF, 1, 1, data=[bytes(16)]))
    add("width-height-4294967295", tiff_stack(0xFFFFFFFF, 0xFFFFFFFF, 1, data=[bytes(16)]))
    add("width-65536-height-65536-u8-16B", tiff_stack(65536, 65536, 1, data=[bytes(16)]))
    add("width-1e6-u32-16B", tiff_stack(1000000, 1000, 2, bps=32, data=[bytes(16)] * 2))
    add("pages-differ-in-width", tiff_stack(8, 8, 3, page_overrides={2: {256: (4, [7])}}))
    add("pages-differ-in-bits", tiff_stack(8, 8, 3, page_overrides={1: {258: (3, [16])}}))
    add("strip-past-eof", tiff_stack(8, 8, 2, overrides={273: (4, [0x7FFFFFF0])}))
    # a strip byte count larger than the file, or 0, is tolerated by libtiff too (it reads
    # or estimates what the image needs): either outcome is fine
    add("strip-count-too-big", tiff_stack(8, 8, 2, overrides={279: (4, [0x7FFFFFF0])}),
        expect="any")
    add("strip-count-too-small", tiff_stack(8, 8, 2, overrides={279: (4, [3])}))
    add("strip-count-0", tiff_stack(8, 8, 2, overrides={279: (4, [0])}), expect="any")
    add("strip-offsets-missing", tiff_stack(8, 8, 2, overrides={273: None}))
    add("strip-counts-missing", tiff_stack(8, 8, 2, overrides={279: None}),
        expect="any")
    add("rows-per-strip-0", tiff_stack(8, 8, 2, overrides={278: (4, [0])}))
    add("strip-offsets-2-counts-1", tiff_stack(8, 8, 2, overrides={273: (4, [8, 72])}))
    add("width-tag-missing", tiff_stack(8, 8, 2, overrides={256: None}))
    add("tag-type-99", tiff_stack(8, 8, 2, overrides={339: (3, [1])},
                                   page_overrides={0: {}}).replace(b"\x53\x01\x03\x00",
                                                                   b"\x53\x01\x63\x00"),
        expect="any")
    add("description-count-2G", tiff_stack(8, 8, 2, overrides={270: (2, b"x" * 8)}).replace(
        b"\x0e\x01\x02\x00\x08\x00\x00\x00", b"\x0e\x01\x02\x00\x00\x00\x00\x80"),
        expect="any", note="an unreadable description may be ignored")
    # sample formats
    for bps, sf, name in [(7, 1, "bits-7"), (64, 1, "bits-64-uint"), (64, 3, "bits-64-float"),
                          (1, 1, "bits-1"), (12, 1, "bits-12"), (24, 1, "bits-24"),
                          (16, 2, "int16-signed"), (16, 3, "float16"), (8, 4, "sampleformat-4"),
                          (0, 1, "bits-0"), (65535, 1, "bits-65535")]:
        nbytes = 8 * 8 * max(bps, 8) // 8
        add(name, tiff_stack(8, 8, 2, bps=bps, sfmt=sf, data=[bytes(nbytes)] * 2))
    add("rgb-3-samples", tiff_stack(8, 8, 2, data=[bytes(192)] * 2,
                                    overrides={277: (3, [3]), 262: (3, [2]),
                                               258: (3, [8, 8, 8])}))
    add("compression-lzw-garbage", tiff_stack(8, 8, 2, compression=5,
                                              data=[bytes(range(64))] * 2))
    add("compression-deflate-garbage", tiff_stack(8, 8, 2, compression=8,
                                                  data=[b"\x78\x9c" + bytes(range(62))] * 2))
    add("compression-jpeg-7", tiff_stack(8, 8, 2, compression=7, data=[bytes(64)] * 2))
    add("compression-65000", tiff_stack(8, 8, 2, compression=65000, data=[bytes(64)] * 2))
    add("photometric-palette", tiff_stack(8, 8, 2, overrides={262: (3, [3])}))
    # ImageJ metadata
    for sp, name in [("-1", "spacing-neg1"), ("nan", "spacing-nan"), ("0", "spacing-0"),
                     ("inf", "spacing-inf"), ("1e308", "spacing-1e308"),
                     ("1e-300", "spacing-1e-300"), ("20abc", "spacing-garbage")]:
        add("imagej-" + name, tiff_stack(16, 16, 4, desc=imagej_desc(4, spacing=sp)))
        add("imagej-" + name + "-measure",
            tiff_stack(16, 16, 4, desc=imagej_desc(4, spacing=sp)), cmd="measure")
    add("imagej-unit-parsec", tiff_stack(16, 16, 4, desc=imagej_desc(4, unit="parsec")),
        expect="any", note="unknown unit: refusing or warning + 1 m are both acceptable")
    add("imagej-unit-empty", tiff_stack(16, 16, 4, desc=imagej_desc(4, unit="")), expect="any")
    add("imagej-images-100000", tiff_stack(16, 16, 4, desc=imagej_desc(100000)), expect="any")
    add("imagej-xres-0", tiff_stack(16, 16, 4, desc=imagej_desc(4), xres=(0, 1)), expect="any")
    add("imagej-xres-den-0", tiff_stack(16, 16, 4, desc=imagej_desc(4), xres=(1, 0)),
        expect="any")
    add("imagej-xres-tiny", tiff_stack(16, 16, 4, desc=imagej_desc(4, unit="m"),
                                       xres=(0xFFFFFFFF, 1)))
    add("imagej-xres-huge-spacing", tiff_stack(16, 16, 4, desc=imagej_desc(4, unit="m"),
                                               xres=(1, 0xFFFFFFFF)))
    add("imagej-desc-not-terminated", tiff_stack(16, 16, 4, overrides={
        270: (2, b"ImageJ=1.11a\nspacing=")}), expect="any")
    add("desc-1MB", tiff_stack(16, 16, 2, desc="ImageJ=1.11a\n" + "x" * (1 << 20)),
        expect="any")
    add("big-endian-u16-valid", tiff_stack(16, 16, 4, bps=16, bo=">", desc=imagej_desc(4)),
        expect="any")
    return C


def fam_nrrd(ctx):
    C = []

    def add(name, data, expect="fail", cmd="info", files=None, extra_argv=(), **kw):
        argv = [cmd, "x.nrrd"] + (["out.tif"] if cmd == "convert" else []) + list(extra_argv)
        f = {"x.nrrd": data}
        f.update(files or {})
        C.append(Case("nrrd", name, argv, f, expect, **kw))

    raw = ctx.read("grey.raw")  # 16x48x48 u16 little-endian
    good_raw = nrrd(nrrd_fields(), raw)
    good_gz = nrrd(nrrd_fields(encoding="gzip"), gz(raw))
    add("crafted-valid-raw", good_raw, expect="ok")
    add("crafted-valid-gzip", good_gz, expect="ok")
    add("crafted-valid-raw-convert", good_raw, expect="ok", cmd="convert")
    add("crafted-valid-big-endian", nrrd(nrrd_fields(endian="big"),
                                         b"".join(raw[i + 1:i + 2] + raw[i:i + 1]
                                                  for i in range(0, len(raw), 2))), expect="ok")
    # missing fields
    for fld in ["type", "dimension", "sizes", "encoding"]:
        add("missing-" + fld, nrrd(nrrd_fields(drop=(fld,)), raw))
    add("missing-endian", nrrd(nrrd_fields(drop=("endian",)), raw), expect="any")
    add("missing-spacings", nrrd(nrrd_fields(drop=("spacings", "units")), raw), expect="any")
    add("missing-magic", nrrd(nrrd_fields(), raw, magic="")[1:])
    add("magic-NRRD0009", nrrd(nrrd_fields(), raw, magic="NRRD0009"), expect="any")
    add("magic-NRRX0004", nrrd(nrrd_fields(), raw, magic="NRRX0004"))
    add("header-only-no-blank-line", ("NRRD0004\n" + "".join(
        "%s: %s\n" % kv for kv in nrrd_fields())).encode())
    add("empty-file", b"")
    add("magic-only", b"NRRD0004\n")
    add("crlf-header", nrrd(nrrd_fields(), raw, sep="\r\n"), expect="any")
    # absurd sizes
    small = bytes(ctx.rng.randrange(256) for _ in range(2048))
    add("sizes-1e5-cubed-raw-2KB", nrrd(nrrd_fields(sizes="100000 100000 100000"), small))
    add("sizes-1e5-cubed-gzip-2KB", nrrd(nrrd_fields(sizes="100000 100000 100000",
                                                     encoding="gzip"), gz(small)))
    add("sizes-1e5-cubed-gzip-zeros", nrrd(nrrd_fields(sizes="100000 100000 100000",
                                                       encoding="gzip"), gz(bytes(1 << 20))))
    add("sizes-1e5-cubed-gzip-convert", nrrd(nrrd_fields(sizes="100000 100000 100000",
                                                         encoding="gzip"), gz(small)),
        cmd="convert")
    add("sizes-2000-cubed-gzip-2KB", nrrd(nrrd_fields(sizes="2000 2000 2000", typ="uint8",
                                                      encoding="gzip"), gz(small)))
    for s, name in [("-48 48 16", "sizes-negative-x"), ("48 48 -16", "sizes-negative-z"),
                    ("0 48 16", "sizes-zero"), ("0 0 0", "sizes-all-zero"),
                    ("18446744073709551615 1 1", "sizes-u64-max"),
                    ("18446744073709551616 1 1", "sizes-u64-max-plus-1"),
                    ("4294967296 4294967296 2", "sizes-product-overflow"),
                    ("48 48", "sizes-fewer-than-dimension"),
                    ("48 48 16 1", "sizes-more-than-dimension"),
                    ("48.5 48 16", "sizes-fractional"), ("4.8e1 48 16", "sizes-exponent"),
                    ("0x30 48 16", "sizes-hex"), ("", "sizes-empty"),
                    ("48 48 15", "sizes-smaller-than-payload")]:
        add(name, nrrd(nrrd_fields(sizes=s), raw))
    add("sizes-smaller-than-payload-gzip", nrrd(nrrd_fields(sizes="48 48 15",
                                                             encoding="gzip"), gz(raw)))
    add("sizes-larger-than-payload-gzip", nrrd(nrrd_fields(sizes="48 48 17",
                                                            encoding="gzip"), gz(raw)))
    # dimension
    add("dimension-2", nrrd(nrrd_fields(sizes="48 48", dimension=2,
                                        spacings="0.02 0.02", units='"mm" "mm"'),
                            raw[:48 * 48 * 2]), expect="any")
    add("dimension-4-size1", nrrd(nrrd_fields(sizes="1 48 48 16", dimension=4,
                                              spacings="nan 0.02 0.02 0.02", units=None),
                                  raw), expect="any")
    add("dimension-4-size2", nrrd(nrrd_fields(sizes="2 48 48 8", dimension=4,
                                              spacings="nan 0.02 0.02 0.02", units=None), raw))
    add("dimension-1", nrrd(nrrd_fields(sizes="36864", dimension=1, spacings="0.02",
                                        units=None), raw))
    add("dimension-0", nrrd(nrrd_fields(sizes="", dimension=0, spacings=None, units=None), raw))
    add("dimension-minus-3", nrrd(nrrd_fields(dimension=-3), raw))
    add("dimension-1e9", nrrd(nrrd_fields(dimension=1000000000), raw))
    add("dimension-text", nrrd(nrrd_fields(dimension="three"), raw))
    # kinds
    add("kinds-rgb-color", nrrd(nrrd_fields(sizes="3 48 16", kinds="RGB-color domain domain"),
                                raw[:3 * 48 * 16 * 2]))
    add("kinds-vector", nrrd(nrrd_fields(sizes="2 48 16", kinds="vector domain domain"),
                             raw[:2 * 48 * 16 * 2]))
    add("kinds-3-color", nrrd(nrrd_fields(kinds="domain domain 3-color"), raw))
    add("kinds-too-few", nrrd(nrrd_fields(kinds="domain"), raw), expect="any")
    # types
    for t, name, ok in [("int16", "type-int16", "any"), ("double", "type-double", "any"),
                        ("block", "type-block", "fail"), ("uint64", "type-uint64", "any"),
                        ("quaternion", "type-unknown", "fail"), ("", "type-empty", "fail")]:
        add(name, nrrd(nrrd_fields(typ=t), raw + raw + raw + raw), expect=ok)
    # payload problems
    add("trailing-garbage-raw", nrrd(nrrd_fields(), raw + b"GARBAGE" * 100))
    add("trailing-garbage-gzip", nrrd(nrrd_fields(encoding="gzip"), gz(raw) + b"GARBAGE" * 100))
    add("trailing-second-gzip-member", nrrd(nrrd_fields(encoding="gzip"), gz(raw) + gz(b"xx")))
    add("truncated-raw-half", good_raw[:len(good_raw) - len(raw) // 2])
    add("truncated-raw-1", good_raw[:-1])
    add("truncated-raw-no-payload", good_raw[:len(good_raw) - len(raw)])
    g = gz(raw)
    add("truncated-gzip-half", nrrd(nrrd_fields(encoding="gzip"), g[:len(g) // 2]))
    add("truncated-gzip-no-trailer", nrrd(nrrd_fields(encoding="gzip"), g[:-8]))
    add("truncated-gzip-1", nrrd(nrrd_fields(encoding="gzip"), g[:-1]))
    for i in range(5):
        pos = 10 + ctx.rng.randrange(len(g) - 18)
        add("gzip-bit-flip-%d-at-%d" % (i, pos),
            nrrd(nrrd_fields(encoding="gzip"), flip_bit(g, pos, ctx.rng.randrange(8))))
    add("gzip-crc-flip", nrrd(nrrd_fields(encoding="gzip"), flip_bit(g, len(g) - 6, 3)))
    add("gzip-isize-flip", nrrd(nrrd_fields(encoding="gzip"), flip_bit(g, len(g) - 3, 1)))
    add("gzip-bit-flip-convert", nrrd(nrrd_fields(encoding="gzip"),
                                      flip_bit(g, len(g) // 2, 5)), cmd="convert")
    add("gzip-payload-not-gzip", nrrd(nrrd_fields(encoding="gzip"), raw))
    add("encoding-bzip2", nrrd(nrrd_fields(encoding="bzip2"), raw))
    add("encoding-text", nrrd(nrrd_fields(encoding="ascii"), b"1 2 3\n" * 10))
    # spacings
    for sp, name in [("1e297 1 1", "spacings-1e297"), ("nan nan nan", "spacings-nan"),
                     ("0.02 nan 0.02", "spacings-one-nan"), ("-0.02 0.02 0.02", "spacings-neg"),
                     ("0 0 0", "spacings-zero"), ("inf 1 1", "spacings-inf"),
                     ("1e-300 1e-300 1e-300", "spacings-1e-300"), ("a b c", "spacings-text")]:
        # NaN is NRRD's own "unknown spacing" (teem): read as a volume without a voxel size,
        # with the usual warning (project decision, docs/decisions.md), so either outcome is
        # acceptable there; every other impossible value must be refused.
        ex = "any" if "nan" in name else "fail"
        add(name, nrrd(nrrd_fields(spacings=sp), raw), expect=ex)
        add(name + "-measure", nrrd(nrrd_fields(spacings=sp, typ="uint32"),
                                    ctx.read("labels.nii")[352:]), cmd="measure",
            extra_argv=["--out", "m.csv"], expect=ex)
    add("spacings-1e297-override", nrrd(nrrd_fields(spacings="1e297 1 1"), raw), expect="ok",
        extra_argv=["--voxel-size", "20um"])
    add("space-directions-nan", nrrd(nrrd_fields(spacings=None, extra=[
        ("space directions", "(nan,0,0) (0,1,0) (0,0,1)")]), raw), expect="any")
    add("space-directions-garbage", nrrd(nrrd_fields(spacings=None, extra=[
        ("space directions", "(1,0 (0,1,0) (0,0,1)")]), raw))
    add("space-units-parsec", nrrd(nrrd_fields(extra=[("space units", '"pc" "pc" "pc"')]), raw),
        expect="any")
    add("byte-skip-huge", nrrd(nrrd_fields(extra=[("byte skip", "18446744073709551615")]), raw))
    # NRRD's `byte skip: -1` (data at the end of the file) is legal for raw encoding
    add("byte-skip-minus-1", nrrd(nrrd_fields(extra=[("byte skip", "-1")]), raw), expect="any")
    # a line skip the file cannot satisfy: ignoring the field reads the wrong bytes
    add("line-skip-huge", nrrd(nrrd_fields(extra=[("line skip", "99999999")]), raw))
    # detached data
    hdr = lambda df, enc="raw": nrrd(nrrd_fields(encoding=enc, extra=[("data file", df)]))
    add("data-file-missing", hdr("nothere.raw"))
    add("data-file-short", hdr("short.raw"), files={"short.raw": raw[:1000]})
    add("data-file-valid", hdr("d.raw"), files={"d.raw": raw}, expect="ok")
    add("data-file-itself", hdr("x.nrrd"))
    add("data-file-dir", hdr("."))
    add("data-file-dev-zero", hdr("/dev/zero"), expect="any",
        note="reading 73,728 bytes of zeros from /dev/zero is a valid volume")
    add("data-file-dev-zero-huge", nrrd(nrrd_fields(sizes="100000 100000 100000",
                                                    extra=[("data file", "/dev/zero")])))
    add("data-file-dev-zero-gzip", hdr("/dev/zero", "gzip"))
    add("data-file-list", hdr("LIST"), expect="any")
    add("data-file-format-string", hdr("slice%03d.raw 0 15 1"))
    add("data-file-urandom", nrrd(nrrd_fields(sizes="1000 1000 1000", encoding="gzip",
                                              extra=[("data file", "/dev/urandom")])))
    # header-line length
    add("header-line-1MB-no-newline", b"NRRD0004\n# " + b"x" * (1 << 20))
    add("header-line-1MB-field", b"NRRD0004\ntype: " + b"u" * (1 << 20) + b"\n\n" + raw)
    add("header-1MB-first-line", b"NRRD0004" + b"y" * (1 << 20) + b"\n")
    add("header-20000-comment-lines", nrrd([("#", "c")] * 0 + nrrd_fields(), raw).replace(
        b"NRRD0004\n", b"NRRD0004\n" + b"# comment\n" * 20000, 1), expect="ok")
    add("header-binary-garbage", b"NRRD0004\n" + bytes(ctx.rng.randrange(256)
                                                        for _ in range(4096)))
    add("duplicate-sizes-field", nrrd(nrrd_fields(extra=[("sizes", "100000 100000 100000")]),
                                      raw), expect="any")
    return C


def fam_nifti(ctx):
    C = []
    base = ctx.read("grey.nii")  # 16x48x48 u16, vox_offset 352

    def add(name, data, expect="fail", both=True, cmd="info", extra_argv=(), **kw):
        for ext, gzo in ([(".nii", False), (".nii.gz", True)] if both else [(".nii", False)]):
            fn = "x" + ext
            argv = [cmd, fn] + (["out.nrrd"] if cmd == "convert" else []) + list(extra_argv)
            C.append(Case("nifti", name + ("-gz" if gzo else ""), argv,
                          {fn: gz(data) if gzo else data}, expect, **kw))

    P = lambda patches: nii_patch(base, patches)
    hdr = base[:352]
    add("valid-patched-nothing", base, expect="ok")
    add("dims-32767-cubed-2KB", nii_patch(hdr, [(40, "8h", (3, 32767, 32767, 32767, 1, 1, 1, 1))])
        + bytes(2048))
    add("dims-32767-cubed-2KB-convert", nii_patch(hdr, [(40, "8h", (3, 32767, 32767, 32767, 1,
                                                                     1, 1, 1))]) + bytes(2048),
        cmd="convert")
    add("dims-2000-cubed-u8-2KB", nii_patch(hdr, [(40, "8h", (3, 2000, 2000, 2000, 1, 1, 1, 1)),
                                                  (70, "hh", (2, 8))]) + bytes(2048))
    add("dims-negative", P([(40, "8h", (3, -48, 48, 16, 1, 1, 1, 1))]))
    add("dims-zero", P([(40, "8h", (3, 0, 48, 16, 1, 1, 1, 1))]))
    add("dims-4d-t2", P([(40, "8h", (4, 48, 48, 8, 2, 1, 1, 1))]))
    add("dims-4d-t1", P([(40, "8h", (4, 48, 48, 16, 1, 1, 1, 1))]), expect="any")
    add("dims-5d-ignored-garbage", P([(40, "8h", (3, 48, 48, 16, -7, 0, 99, 1))]), expect="any")
    for d0, exp in [(0, "fail"), (8, "any"), (-1, "fail"), (9, "fail"), (2, "any"),
                    (32767, "fail"), (-32768, "fail")]:
        add("dim0-%d" % d0, P([(40, "h", d0)]), expect=exp)
    for dt, bp, exp in [(1, 1, "fail"), (128, 24, "fail"), (2048, 128, "fail"),
                        (0, 0, "fail"), (4, 16, "any"), (16, 32, "any"), (64, 64, "any"),
                        (768, 32, "any"), (32767, 16, "fail"), (-1, 16, "fail")]:
        add("datatype-%d-bitpix-%d" % (dt, bp), P([(70, "hh", (dt, bp))]) + bytes(6 * 36864),
            expect=exp)
    # bitpix contradicting datatype: nibabel's header check fixes bitpix from datatype, so
    # reading by datatype or refusing are both acceptable
    for bp, name in [(8, "8-for-u16"), (32, "32-for-u16"), (0, "0"), (-16, "negative")]:
        add("bitpix-" + name, P([(72, "h", bp)]), expect="any")
    for vo, name in [(1e12, "1e12"), (1e30, "1e30"), (-5.0, "minus5"), (float("nan"), "nan"),
                     (float("inf"), "inf"), (0.0, "0"), (352.5, "352.5"),
                     (100.0, "100"), (4e9, "4e9")]:
        add("vox-offset-" + name, P([(108, "f", vo)]))
    # an odd but legal offset: the voxels are read from there (the .nii.gz then has one byte
    # left over after them)
    add("vox-offset-351", P([(108, "f", 351.0)]), expect="any")
    add("vox-offset-0-nii-pair-magic", P([(108, "f", 0.0), (344, "4s", b"ni1\0")]), both=False)
    add("vox-offset-1000-short", P([(108, "f", 1000.0)]))
    add("scl-slope-1e38", P([(112, "f", 1e38)]))
    add("scl-slope-1e38-measure", P([(112, "f", 1e38)]), cmd="convert")
    add("scl-slope-nan", P([(112, "f", float("nan"))]), expect="any",
        note="NIfTI: scl_slope 0 or NaN means no scaling")
    add("scl-slope-inf", P([(112, "f", float("inf"))]), expect="any",
        note="nibabel: a non-finite slope means no scaling")
    add("scl-slope-0", P([(112, "f", 0.0)]), expect="any")
    add("scl-slope-negative", P([(112, "f", -1.0)]), expect="any")
    add("scl-slope-2", P([(112, "f", 2.0)]), expect="any")
    add("scl-inter-nan", P([(112, "f", 1.0), (116, "f", float("nan"))]))
    add("scl-inter-inf", P([(112, "f", 1.0), (116, "f", float("inf"))]))
    add("scl-inter-1e38", P([(112, "f", 1.0), (116, "f", 1e38)]), expect="any",
        note="1e38 + x is still a finite float32")
    for pd, name in [((1.0, 1e35, 1e35, 1e35), "1e35"), ((1.0, 0.0, 0.0, 0.0), "0"),
                     ((1.0, -20.0, 20.0, 20.0), "negative"),
                     ((1.0, float("nan"), 20.0, 20.0), "nan"),
                     ((1.0, float("inf"), 20.0, 20.0), "inf"),
                     ((1.0, 1e-30, 1e-30, 1e-30), "1e-30")]:
        add("pixdim-" + name, P([(76, "4f", pd)]))
        add("pixdim-" + name + "-segment", P([(76, "4f", pd)]), cmd="segment",
            extra_argv=["--out", "seg.tif"], both=False)
    add("pixdim-1e35-override", P([(76, "4f", (1.0, 1e35, 1e35, 1e35))]), expect="ok",
        extra_argv=["--voxel-size", "20um"])
    add("xyzt-units-garbage", P([(123, "B", 0xFF)]), expect="any")
    for sz, name in [(0, "0"), (347, "347"), (540, "540-nifti2"), (-1, "minus1"),
                     (0x5C010000, "byteswapped-348-wrong")]:
        add("sizeof-hdr-" + name, P([(0, "i", sz)]))
    add("magic-garbage", P([(344, "4s", b"xyz\0")]))
    add("magic-n+2", P([(344, "4s", b"n+2\0")]))
    add("big-endian-header-le-data", b"".join([
        struct.pack(">i", 348), base[4:40], struct.pack(">8h", 3, 48, 48, 16, 1, 1, 1, 1),
        base[56:70], struct.pack(">hh", 512, 16), base[74:76],
        struct.pack(">8f", 1, 20, 20, 20, 1, 0, 0, 0), struct.pack(">f", 352.0),
        struct.pack(">ff", 1.0, 0.0), base[120:]]), expect="any",
        note="big-endian header: the data is then read big-endian (values differ, still valid)")
    # truncations
    for at in [0, 4, 100, 347, 348, 352, len(base) // 2, len(base) - 1]:
        add("trunc-%d" % at, base[:at], both=False)
    g = gz(base)
    for at in [10, len(g) // 2, len(g) - 4, len(g) - 1]:
        C.append(Case("nifti", "trunc-gz-%d" % at, ["info", "x.nii.gz"], {"x.nii.gz": g[:at]}))
    # bit flips in the gzip payload (CRC must catch them)
    for i in range(6):
        pos = 10 + ctx.rng.randrange(len(g) - 18)
        C.append(Case("nifti", "gz-bit-flip-%d-at-%d" % (i, pos), ["info", "x.nii.gz"],
                      {"x.nii.gz": flip_bit(g, pos, ctx.rng.randrange(8))}))
    C.append(Case("nifti", "gz-crc-flip", ["info", "x.nii.gz"],
                  {"x.nii.gz": flip_bit(g, len(g) - 7, 2)}))
    C.append(Case("nifti", "gz-trailing-garbage", ["info", "x.nii.gz"],
                  {"x.nii.gz": g + b"garbage!" * 10}))
    C.append(Case("nifti", "gz-not-gzip", ["info", "x.nii.gz"], {"x.nii.gz": base},
                  expect="any", note="an uncompressed file named .nii.gz"))
    C.append(Case("nifti", "nii-is-gzip", ["info", "x.nii"], {"x.nii": g}, expect="any"))
    C.append(Case("nifti", "trailing-garbage-nii", ["info", "x.nii"],
                  {"x.nii": base + b"garbage!" * 10}, expect="any",
                  note="padding after the voxels of an uncompressed .nii is allowed"))
    return C


def fam_raw(ctx):
    C = []
    raw = ctx.read("grey.raw")  # 16x48x48 u16 little-endian, 73,728 bytes
    lab = ctx.read("labels.nii")[352:]  # 16x48x48 u32 labels

    def add(name, flags, data=None, expect="fail", cmd="info", fname="r.raw", **kw):
        argv = [cmd, fname]
        if cmd == "convert":
            argv.append("out.nrrd")
        elif cmd in ("segment", "stitch"):
            argv += ["--out", "out.tif"]
        elif cmd == "measure":
            argv += ["--out", "m.csv"]
        C.append(Case("raw", name, argv + list(flags), {fname: raw if data is None else data},
                      expect, **kw))

    r8 = bytes(range(8))
    g = ["--shape", "16x48x48", "--dtype", "u16", "--voxel-size", "20um"]
    add("valid-u16", g, expect="ok")
    add("valid-u16-convert", g, expect="ok", cmd="convert")
    add("valid-u16-big-endian", ["--shape", "16x48x48", "--dtype", "u16", "--endian", "big",
                                 "--voxel-size", "20um"], expect="ok")
    add("valid-header-bytes-8", g + ["--header-bytes", "8"], data=bytes(8) + raw, expect="ok")
    add("valid-header-bytes-odd-3", g + ["--header-bytes", "3"], data=bytes(3) + raw,
        expect="ok")
    add("shape-2305843009213693952-f32-hdr8",
        ["--shape", "1x2x2305843009213693952", "--dtype", "f32", "--header-bytes", "8"], r8)
    add("shape-2305843009213693952-f32-hdr8-big",
        ["--shape", "1x2x2305843009213693952", "--dtype", "f32", "--header-bytes", "8",
         "--endian", "big"], r8)
    add("shape-2305843009213693952-f32-hdr8-convert",
        ["--shape", "1x2x2305843009213693952", "--dtype", "f32", "--header-bytes", "8"], r8,
        cmd="convert")
    add("shape-4611686018427387904-u16",
        ["--shape", "1x1x4611686018427387904", "--dtype", "u16"], r8)
    add("shape-u64-max", ["--shape", "1x1x18446744073709551615", "--dtype", "u8"], r8)
    add("shape-u64-max-plus-1", ["--shape", "1x1x18446744073709551616", "--dtype", "u8"], r8)
    add("shape-product-wraps-to-8", ["--shape", "4294967296x4294967296x1", "--dtype", "u8",
                                     "--header-bytes", "8"], bytes(16))
    add("header-bytes-u64-max", g + ["--header-bytes", "18446744073709551615"])
    add("header-bytes-u64-max-big", g + ["--header-bytes", "18446744073709551615",
                                         "--endian", "big"])
    add("header-bytes-u64-max-plus-1", g + ["--header-bytes", "18446744073709551616"])
    add("header-bytes-minus-1", g + ["--header-bytes=-1"])
    add("header-bytes-text", g + ["--header-bytes", "eight"])
    add("header-bytes-past-eof", g + ["--header-bytes", "100000"])
    for s, name in [("0x1x1", "shape-0x1x1"), ("1x0x1", "shape-1x0x1"), ("0x0x0", "shape-0x0x0"),
                    ("axbxc", "shape-non-numeric"), ("16x48", "shape-two-axes"),
                    ("16x48x48x1", "shape-four-axes"), ("16*48*48", "shape-stars"),
                    ("", "shape-empty"), ("16x48x48x", "shape-trailing-x"),
                    ("1e3x1x1", "shape-exponent"), ("-16x48x48", "shape-negative"),
                    ("16.0x48x48", "shape-float"), ("16x48x47", "shape-too-small-for-file"),
                    ("16x48x49", "shape-too-big-for-file"), ("\u0661\u0666x48x48",
                                                             "shape-arabic-digits"),
                    ("16X48X48", "shape-capital-x")]:
        add(name, ["--shape=" + s, "--dtype", "u16", "--voxel-size", "20um"],
            expect="any" if name == "shape-capital-x" else "fail")
    for d in ["u64", "i16", "float", "", "f64", "U16", "u16 ", "uint16"]:
        add("dtype-%s" % (d.strip().replace(" ", "_") or "empty") + ("-space" if d.endswith(" ") else ""),
            ["--shape", "16x48x48", "--dtype=" + d], expect="any" if d in ("U16", "uint16") else "fail")
    add("dtype-u8-wrong-size", ["--shape", "16x48x48", "--dtype", "u8"])
    add("dtype-f32-wrong-size", ["--shape", "16x48x48", "--dtype", "f32"])
    add("dtype-missing", ["--shape", "16x48x48"])
    add("shape-missing", ["--dtype", "u16"])
    add("endian-middle", g + ["--endian", "middle"])
    add("endian-empty", g + ["--endian="])
    add("empty-file", ["--shape", "1x1x1", "--dtype", "u8"], b"")
    add("empty-file-shape-0", ["--shape", "0x0x0", "--dtype", "u8"], b"")
    add("f32-nan-inf-values", ["--shape", "1x2x2", "--dtype", "f32", "--voxel-size", "20um"],
        struct.pack("<4f", float("nan"), float("inf"), float("-inf"), 1.0), expect="any")
    add("f32-all-nan-segment", ["--shape", "4x8x8", "--dtype", "f32", "--voxel-size", "20um"],
        struct.pack("<f", float("nan")) * 256, cmd="segment")
    add("u16-constant-segment", ["--shape", "4x8x8", "--dtype", "u16", "--voxel-size", "20um"],
        bytes(512), cmd="segment", expect="any")
    add("u32-labels-measure", ["--shape", "16x48x48", "--dtype", "u32", "--voxel-size", "20um"],
        lab, cmd="measure", expect="ok")
    add("u32-labels-measure-shape-wrong", ["--shape", "48x48x16", "--dtype", "u32",
                                           "--voxel-size", "20um"], lab, cmd="measure",
        expect="ok", note="a transposed shape is a valid (other) volume")
    add("u32-labels-huge-ids-measure", ["--shape", "1x4x4", "--dtype", "u32",
                                        "--voxel-size", "20um"],
        struct.pack("<16I", *([0xFFFFFFFF] * 8 + [0] * 8)), cmd="measure", expect="any")
    add("u32-labels-16-distinct-huge-ids-fractal", ["--shape", "1x4x4", "--dtype", "u32"],
        struct.pack("<16I", *[0xFFFFFFFF - i * 99991 for i in range(16)]), cmd="fractal",
        expect="any")
    add("f32-labels-stitch", ["--shape", "16x48x48", "--dtype", "f32"], lab, cmd="stitch")
    add("raw-is-directory", ["--shape", "1x1x1", "--dtype", "u8"], None, fname="d.raw/x")
    C[-1].argv[1] = "d.raw"
    add("raw-dev-zero", ["--shape", "1x1x8", "--dtype", "u8"], None, fname="unused.raw")
    C[-1].argv[1] = "/dev/zero"
    add("raw-nonexistent", ["--shape", "1x1x8", "--dtype", "u8"], None, fname="unused.raw")
    C[-1].argv[1] = "missing.raw"
    add("raw-flags-on-tiff", ["--shape", "1x1x8", "--dtype", "u8"], ctx.read("plain.tif"),
        fname="x.tif", expect="any", note="raw flags on a self-describing file: ignored or refused")
    return C


def _cube_variants():
    v, f = cube_mesh(1.0)
    out = {}
    out["open-surface"] = (v, f[:-2])
    v2, f2 = cube_mesh(1.0, (3.0, 0.0, 0.0))
    out["two-disjoint-cubes"] = (v + v2, f + [(a + 8, b + 8, c + 8) for a, b, c in f2])
    out["duplicated-faces"] = (v, f + f)
    out["one-face-duplicated"] = (v, f + f[:1])
    out["non-manifold-fin"] = (v + [(0.5, -1.0, 0.0)], f + [(0, 4, 8)])
    v3, f3 = cube_mesh(1.0, (1.0, 1.0, 0.0))  # shares the edge x=1,y=1 with the first
    out["non-manifold-two-cubes-share-edge"] = (v + v3, f + [(a + 8, b + 8, c + 8)
                                                             for a, b, c in f3])
    out["coplanar-flat"] = ([(x, y, 0.0) for x, y, _ in v], f)
    out["all-points-one-point"] = ([(0.0, 0.0, 0.0)] * 8, f)
    out["collinear"] = ([(x + y + z, 0.0, 0.0) for x, y, z in v], f)
    out["inverted-orientation"] = (v, [(a, c, b) for a, b, c in f])
    out["mixed-orientation"] = (v, [(a, c, b) if i % 3 == 0 else (a, b, c)
                                    for i, (a, b, c) in enumerate(f)])
    out["degenerate-triangles-added"] = (v, f + [(0, 0, 1), (2, 2, 2)])
    vn = list(v)
    vn[7] = (float("nan"), 1.0, 1.0)
    out["nan-coordinate"] = (vn, f)
    vi = list(v)
    vi[7] = (float("inf"), 1.0, 1.0)
    out["inf-coordinate"] = (vi, f)
    vb = list(v)
    vb[7] = (1e38, 1.0, 1.0)
    out["coordinate-1e38"] = (vb, f)
    out["cube-1e-12-m"] = cube_mesh(1e-12)
    out["cube-1e6-m"] = cube_mesh(1e6)
    out["cube-offset-1e9"] = cube_mesh(1.0, (1e9, 1e9, 1e9))
    return out


CUBE_VARIANT_EXPECT = {
    # (measure, fractal, crush); 'any' where both a refusal and a result are defensible
    "open-surface": ("fail", "fail", "fail"),
    "two-disjoint-cubes": ("any", "any", "fail"),
    "duplicated-faces": ("fail", "fail", "fail"),
    "one-face-duplicated": ("fail", "fail", "fail"),
    "non-manifold-fin": ("fail", "fail", "fail"),
    "non-manifold-two-cubes-share-edge": ("any", "any", "fail"),
    "coplanar-flat": ("fail", "fail", "fail"),
    "all-points-one-point": ("fail", "fail", "fail"),
    "collinear": ("fail", "fail", "fail"),
    "inverted-orientation": ("any", "any", "any"),
    # the readers re-orient an inconsistently wound closed surface (the volume comes out right)
    "mixed-orientation": ("any", "any", "any"),
    "degenerate-triangles-added": ("any", "any", "any"),
    "nan-coordinate": ("fail", "fail", "fail"),
    "inf-coordinate": ("fail", "fail", "fail"),
    # a finite (f32) but absurd spike: still a closed polyhedron
    "coordinate-1e38": ("any", "any", "fail"),
    # sizes outside the tool's own plausible range for a voxel (0.1 nm .. 1 m): a result
    # is defensible for the geometry (measure/fractal scale), not for a sand-crushing test
    "cube-1e-12-m": ("any", "any", "fail"),
    "cube-1e6-m": ("any", "any", "fail"),
    "cube-offset-1e9": ("any", "any", "any"),
}


def fam_mesh(ctx):
    C = []

    def add(name, ext, data, cmd, expect, unit="1mm", extra=()):
        fn = "g" + ext
        if cmd == "measure":
            argv = ["measure", fn, "--out", "m.csv", "--mesh-unit", unit]
        elif cmd == "fractal":
            argv = ["fractal", fn]
        else:
            argv = ["crush", fn, "--out", "cr", "--mesh-unit", unit, "--blocks", "20"]
        C.append(Case("mesh", "%s-%s" % (name, cmd), argv + list(extra), {fn: data}, expect))

    variants = _cube_variants()
    for vname, (v, f) in variants.items():
        unit = "1m" if vname.startswith("cube-1e") else "1mm"
        exp = CUBE_VARIANT_EXPECT[vname]
        for kind in MESH_WRITERS:
            data = MESH_WRITERS[kind](v, f)
            add("%s-%s" % (vname, kind), MESH_EXT[kind], data, "measure", exp[0], unit)
        add("%s-bstl" % vname, ".stl", stl_binary(v, f), "fractal", exp[1])
        add("%s-obj" % vname, ".obj", obj_text(v, f), "crush", exp[2], unit)
    # empty and truncated, every format
    v, f = icosphere(0.5, 2)
    for kind in MESH_WRITERS:
        data = MESH_WRITERS[kind](v, f)
        ext = MESH_EXT[kind]
        add("empty-%s" % kind, ext, b"", "measure", "fail")
        add("trunc-half-%s" % kind, ext, data[:len(data) // 2], "measure", "fail")
        add("trunc-minus-1-%s" % kind, ext, data[:-1], "measure",
            "any" if kind in ("stl", "ply", "obj") else "fail")
        add("trunc-half-%s" % kind, ext, data[:len(data) // 2], "crush", "fail")
    add("empty-bstl", ".stl", b"", "crush", "fail")
    add("empty-obj", ".obj", b"", "fractal", "fail")
    # binary STL with lying counts
    cv, cf = cube_mesh(1.0)
    add("bstl-declares-1e9-triangles", ".stl", stl_binary(cv, cf, declared=10 ** 9), "measure",
        "fail")
    add("bstl-declares-1e9-triangles", ".stl", stl_binary(cv, cf, declared=10 ** 9), "crush",
        "fail")
    add("bstl-declares-1e9-triangles", ".stl", stl_binary(cv, cf, declared=10 ** 9), "fractal",
        "fail")
    add("bstl-declares-4294967295", ".stl", stl_binary(cv, cf, declared=0xFFFFFFFF),
        "measure", "fail")
    add("bstl-declares-0", ".stl", stl_binary(cv, cf, declared=0), "measure", "fail")
    add("bstl-declares-13-has-12", ".stl", stl_binary(cv, cf, declared=13), "measure", "fail")
    add("bstl-declares-11-has-12", ".stl", stl_binary(cv, cf, declared=11), "measure", "fail")
    hdr_solid = b"solid binary-looking".ljust(80, b" ") + stl_binary(cv, cf)[80:]
    add("bstl-header-starts-with-solid", ".stl", hdr_solid, "measure", "ok")
    add("bstl-only-header", ".stl", stl_binary(cv, cf)[:84], "measure", "fail")
    add("stl-ascii-no-endsolid", ".stl", stl_ascii(cv, cf).replace(b"endsolid hostile\n", b""),
        "measure", "any")
    add("stl-ascii-vertex-2-coords", ".stl", stl_ascii(cv, cf).replace(b"vertex 0.0 0.0 0.0",
                                                                        b"vertex 0.0 0.0", 1),
        "measure", "fail")
    add("stl-ascii-4-vertices-facet", ".stl", stl_ascii(cv, cf).replace(
        b"    endloop", b"      vertex 0.0 0.0 0.0\n    endloop", 1), "measure", "fail")
    add("stl-ascii-text-coords", ".stl", stl_ascii(cv, cf).replace(b"vertex 0.0", b"vertex abc",
                                                                   1), "measure", "fail")
    add("stl-ascii-1MB-line", ".stl", b"solid " + b"x" * (1 << 20) + b"\n" + stl_ascii(cv, cf)[15:],
        "measure", "any")
    # PLY with lying counts and odd headers
    add("ply-ascii-declares-1e12-vertices", ".ply", ply_ascii(cv, cf, declared_vertices=10 ** 12),
        "measure", "fail")
    add("ply-binary-declares-1e12-vertices", ".ply",
        ply_binary(cv, cf, declared_vertices=10 ** 12), "measure", "fail")
    add("ply-binary-declares-1e12-vertices", ".ply",
        ply_binary(cv, cf, declared_vertices=10 ** 12), "crush", "fail")
    add("ply-binary-declares-1e12-faces", ".ply", ply_binary(cv, cf, declared_faces=10 ** 12),
        "measure", "fail")
    add("ply-binary-declares-2e9-faces", ".ply", ply_binary(cv, cf, declared_faces=2 * 10 ** 9),
        "fractal", "fail")
    add("ply-declares-minus-1-vertices", ".ply", ply_ascii(cv, cf, declared_vertices=-1),
        "measure", "fail")
    add("ply-declares-u64-max-plus-1", ".ply",
        ply_ascii(cv, cf, declared_vertices=18446744073709551616), "measure", "fail")
    add("ply-format-middle-endian", ".ply",
        ply_binary(cv, cf).replace(b"binary_little_endian", b"binary_middle_endian"),
        "measure", "fail")
    add("ply-no-end-header", ".ply", ply_ascii(cv, cf).replace(b"end_header\n", b""),
        "measure", "fail")
    add("ply-face-list-255", ".ply", ply_binary(cv, cf)[:-13 * len(cf)] + b"".join(
        struct.pack("<B3i", 255, *t) for t in cf), "measure", "fail")
    add("ply-face-list-0", ".ply", ply_ascii(cv, cf).replace(b"3 0 1 3\n", b"0\n"), "measure",
        "fail")
    add("ply-face-index-out-of-range", ".ply", ply_ascii(cv, cf).replace(b"3 0 1 3\n",
                                                                          b"3 0 1 99\n"),
        "measure", "fail")
    add("ply-face-index-negative", ".ply", ply_ascii(cv, cf).replace(b"3 0 1 3\n",
                                                                      b"3 0 1 -1\n"),
        "measure", "fail")
    add("ply-binary-face-index-2147483647", ".ply", ply_binary(cv, cf)[:-13] +
        struct.pack("<B3i", 3, 1, 7, 0x7FFFFFFF), "crush", "fail")
    add("ply-vertex-property-double", ".ply", ply_ascii(cv, cf).replace(b"property float x",
                                                                         b"property double x"),
        "measure", "ok")
    add("ply-property-list-vertex", ".ply", ply_ascii(cv, cf).replace(
        b"property float x", b"property list uchar float x"), "measure", "fail")
    add("ply-no-face-element", ".ply", b"ply\nformat ascii 1.0\nelement vertex 3\n"
        b"property float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n",
        "measure", "fail")
    add("ply-header-only", ".ply", ply_ascii(cv, cf).split(b"end_header\n")[0] + b"end_header\n",
        "measure", "fail")
    # OBJ indices
    add("obj-index-out-of-range", ".obj", obj_text(cv, cf).replace(b"f 1 2 4", b"f 1 2 99"),
        "measure", "fail")
    add("obj-index-out-of-range", ".obj", obj_text(cv, cf).replace(b"f 1 2 4", b"f 1 2 99"),
        "crush", "fail")
    add("obj-index-negative-100", ".obj", obj_text(cv, cf).replace(b"f 1 2 4", b"f 1 2 -100"),
        "measure", "fail")
    add("obj-index-negative-100", ".obj", obj_text(cv, cf).replace(b"f 1 2 4", b"f 1 2 -100"),
        "fractal", "fail")
    add("obj-index-zero", ".obj", obj_text(cv, cf).replace(b"f 1 2 4", b"f 0 2 4"), "measure",
        "fail")
    add("obj-index-i64-overflow", ".obj", obj_text(cv, cf).replace(
        b"f 1 2 4", b"f 1 2 99999999999999999999999"), "measure", "fail")
    add("obj-index-i64-min", ".obj", obj_text(cv, cf).replace(
        b"f 1 2 4", b"f 1 2 -9223372036854775808"), "measure", "fail")
    # relative (negative) indices that are in range are legal OBJ
    rel = ["# relative indices"] + ["v %r %r %r" % p for p in cv]
    rel += ["f %d %d %d" % (a - 8, b - 8, c - 8) for a, b, c in cf]
    add("obj-relative-indices-valid", ".obj", ("\n".join(rel) + "\n").encode(), "measure", "ok")
    add("obj-slash-format", ".obj", b"\n".join(
        [b"v %r %r %r" % p for p in cv] + [b"vt 0 0"] +
        [b"f %d/1/1 %d/1/1 %d/1/1" % (a + 1, b + 1, c + 1) for a, b, c in cf]) + b"\n",
        "measure", "ok")
    add("obj-two-vertex-face", ".obj", obj_text(cv, cf).replace(b"f 1 2 4", b"f 1 2"),
        "measure", "fail")
    add("obj-quad-faces", ".obj", b"\n".join([b"v %r %r %r" % p for p in cv] + [
        b"f 1 2 4 3", b"f 5 7 8 6", b"f 1 5 6 2", b"f 3 4 8 7", b"f 1 3 7 5", b"f 2 6 8 4"]) +
        b"\n", "measure", "any")
    add("obj-no-faces", ".obj", b"\n".join([b"v %r %r %r" % p for p in cv]) + b"\n", "measure",
        "fail")
    add("obj-text-coordinate", ".obj", obj_text(cv, cf).replace(b"v 0.0 0.0 0.0",
                                                                b"v zero 0.0 0.0"),
        "measure", "fail")
    add("obj-nan-coordinate", ".obj", obj_text(cv, cf).replace(b"v 0.0 0.0 0.0",
                                                               b"v NaN 0.0 0.0"),
        "fractal", "fail")
    add("obj-binary-garbage", ".obj", bytes(ctx.rng.randrange(256) for _ in range(4096)),
        "measure", "fail")
    add("unknown-extension", ".xyz", stl_binary(cv, cf), "measure", "fail")
    # a big but honest mesh stays cheap
    bv, bf = icosphere(0.5, 5)
    add("icosphere-20480-faces", ".stl", stl_binary(bv, bf), "measure", "ok")
    bv, bf = icosphere(0.5, 4)
    add("icosphere-5120-faces", ".stl", stl_binary(bv, bf), "crush", "ok")
    return C


NAN_RE = r"(?<![A-Za-z_])(NaN|nan|-?inf|Infinity)(?![A-Za-z_])"


def fam_csv(ctx):
    C = []
    rng = ctx.rng
    good = [round(20.0 * (-math.log(1.0 - rng.random())) ** 0.2, 4) for _ in range(20)]
    col = lambda name, vals: name + "\n" + "".join("%s\n" % v for v in vals)

    def wb(name, text, expect="fail", extra=(), files=None, bad=NAN_RE):
        f = {"s.csv": text}
        f.update(files or {})
        C.append(Case("csv", "weibull-" + name, ["weibull", "s.csv"] + list(extra), f, expect,
                      bad_stdout=bad))

    def fit(name, text, expect="fail", x="x", y="y", extra=()):
        C.append(Case("csv", "fit-" + name, ["fit", "f.csv", "--x", x, "--y", y] + list(extra),
                      {"f.csv": text}, expect, bad_stdout=NAN_RE))

    wb("valid", col("strength_mpa", good), "ok")
    wb("valid-json", col("strength_mpa", good), "ok", ["--json"], bad=r"NaN|Infinity")
    wb("empty", "")
    wb("header-only", "strength_mpa\n")
    wb("header-only-no-newline", "strength_mpa")
    wb("blank-lines-only", "\n\n\n")
    wb("non-numeric", col("strength_mpa", good[:5] + ["twelve"] + good[5:]))
    wb("all-non-numeric", col("strength_mpa", ["a", "b", "c"]))
    wb("nan-value", col("strength_mpa", good[:5] + ["NaN"] + good[5:]))
    wb("nan-lowercase", col("strength_mpa", good[:5] + ["nan"] + good[5:]))
    wb("inf-value", col("strength_mpa", good[:5] + ["inf"] + good[5:]))
    wb("minus-inf-value", col("strength_mpa", good[:5] + ["-inf"] + good[5:]))
    wb("negative-strength", col("strength_mpa", good[:5] + ["-3.5"] + good[5:]))
    wb("zero-strength", col("strength_mpa", good[:5] + ["0"] + good[5:]))
    wb("all-zero", col("strength_mpa", ["0"] * 10))
    wb("one-row", col("strength_mpa", good[:1]))
    wb("two-rows", col("strength_mpa", good[:2]), "any")
    wb("all-equal", col("strength_mpa", ["5"] * 10))
    wb("duplicated-columns", "strength_mpa,strength_mpa\n" + "".join(
        "%s,%s\n" % (a, b) for a, b in zip(good, reversed(good))))
    wb("1e308-values", col("strength_mpa", ["%.3e" % (v * 1e306) for v in good]), "any")
    wb("1e-308-values", col("strength_mpa", ["%.3e" % (v * 1e-310) for v in good]), "any")
    wb("1e300-spread", col("strength_mpa", ["1e-300", "1", "1e300"] + good), "any")
    wb("bom", "\ufeff" + col("strength_mpa", good), "any")
    wb("crlf", col("strength_mpa", good).replace("\n", "\r\n"), "any")
    wb("semicolon-decimal-comma", "strength_mpa;d_mm\n" + "".join(
        "%s;1,5\n" % str(v).replace(".", ",") for v in good))
    wb("semicolon-two-columns", "strength_mpa;d_mm\n" + "".join("%s;1.5\n" % v for v in good))
    wb("tab-separated", "strength_mpa\td_mm\n" + "".join("%s\t1.5\n" % v for v in good), "any")
    wb("ragged-rows", "strength_mpa,d_mm\n" + "".join(
        ("%s,1.5\n" if i % 3 else "%s\n") % v for i, v in enumerate(good)))
    wb("quoted-numbers", col("strength_mpa", ['"%s"' % v for v in good]), "any")
    wb("unterminated-quote", col("strength_mpa", good[:3] + ['"12.5'] + good[3:]))
    wb("missing-column", col("strength_mpa", good), extra=["--column", "nope"])
    wb("column-empty-name", col("strength_mpa", good), extra=["--column", ""])
    wb("no-unit-column", col("strength", good), "ok",
       bad=NAN_RE)
    wb("unit-gpa-negative", col("strength_gpa", ["-0.01"] + good[:5]))
    wb("d-force-valid", "d_mm,force_n\n" + "".join(
        "%.3f,%.2f\n" % (1.2 + 0.03 * i, 30 + 2 * i) for i in range(12)), "ok")
    wb("d-force-zero-diameter", "d_mm,force_n\n0,50\n1.2,60\n1.3,70\n1.4,80\n")
    wb("d-force-negative-force", "d_mm,force_n\n1.1,-50\n1.2,60\n1.3,70\n1.4,80\n")
    wb("d-force-nan-diameter", "d_mm,force_n\nnan,50\n1.2,60\n1.3,70\n1.4,80\n")
    wb("d-force-missing-force", "d_mm,other\n1.1,50\n1.2,60\n1.3,70\n")
    wb("d-force-1e308-force", "d_mm,force_n\n1e-300,1e308\n1.2,60\n1.3,70\n1.4,80\n")
    wb("100k-rows", col("strength_mpa", [good[i % 20] * (1 + (i % 7) * 1e-3)
                                         for i in range(100000)]), "ok")
    wb("line-1MB", "strength_mpa\n" + "1" * (1 << 20) + "\n" + "".join("%s\n" % v for v in good))
    wb("binary-garbage", bytes(rng.randrange(256) for _ in range(4096)))
    wb("utf16", col("strength_mpa", good).encode("utf-16"))
    # lab curves (--curves): FILE is the test-id / size table
    curve = "displacement_mm,force_n\n" + "".join(
        "%.3f,%.3f\n" % (0.01 * i, 50 * math.sin(math.pi * i / 40) if i < 40 else 1.0)
        for i in range(50))
    tab = "test_id,d_mm\nc1,1.4\nc2,1.5\nc3,1.6\n"
    curves = {"c1.csv": curve, "c2.csv": curve.replace("50 *", "55 *"), "c3.csv": curve}
    wb("curves-valid", tab, "ok", ["--curves", "c1.csv", "c2.csv", "c3.csv"], files=curves)
    wb("curves-empty-files", tab, "fail", ["--curves", "c1.csv", "c2.csv", "c3.csv"],
       files={"c1.csv": "", "c2.csv": "", "c3.csv": ""})
    wb("curves-nan-force", tab, "fail", ["--curves", "c1.csv", "c2.csv", "c3.csv"],
       files={k: v.replace(",0.000\n", ",nan\n").replace("50.000", "nan")
              .replace("\n0.0", "\nnan") for k, v in curves.items()})
    wb("curves-missing-file", tab, "fail", ["--curves", "c1.csv", "nothere.csv"],
       files={"c1.csv": curve})
    wb("curves-ids-unmatched", "test_id,d_mm\nzz,1.4\n", "fail", ["--curves", "c1.csv"],
       files={"c1.csv": curve})
    wb("curves-drop-fraction-2", tab, "fail", ["--curves", "c1.csv", "c2.csv", "c3.csv",
                                               "--drop-fraction", "2"], files=curves)
    wb("curves-drop-fraction-nan", tab, "fail", ["--curves", "c1.csv", "c2.csv", "c3.csv",
                                                 "--drop-fraction", "nan"], files=curves)
    wb("curves-is-a-directory", tab, "fail", ["--curves", "."])
    # weibull options with absurd values on a valid file
    for name, extra in [("ci-1.5", ["--ci", "1.5"]), ("ci-0", ["--ci", "0"]),
                        ("ci-nan", ["--ci", "nan"]), ("ci-1", ["--ci", "1"]),
                        ("method-bogus", ["--method", "bogus"]),
                        ("ps-bogus", ["--ps", "bogus"]),
                        ("ci-method-bogus", ["--ci-method", "bogus"]),
                        ("bootstrap-0", ["--ci-method", "bootstrap", "--bootstrap", "0"]),
                        ("bootstrap-1", ["--ci-method", "bootstrap", "--bootstrap", "1"]),
                        ("bootstrap-minus-1", ["--bootstrap=-1"])]:
        wb("opt-" + name, col("strength_mpa", good), "any" if name == "bootstrap-1" else "fail",
           extra)
    # fit
    xy = "x,y\n" + "".join("%.3f,%.5f\n" % (1 + 0.1 * i, 2 * math.exp(0.7 * (1 + 0.1 * i)))
                           for i in range(20))
    fit("valid", xy, "ok")
    fit("empty", "")
    fit("header-only", "x,y\n")
    fit("one-row", "x,y\n1,2\n")
    fit("two-rows-linear", "x,y\n1,2\n2,3\n", "any", extra=["--model", "linear"])
    fit("non-numeric", xy.replace("1.000,", "one,"))
    fit("nan", xy.replace("1.000,", "nan,"))
    fit("inf", xy.replace("1.000,", "inf,"))
    fit("all-x-equal", "x,y\n" + "1,%d\n" * 0 + "".join("1,%d\n" % i for i in range(10)))
    fit("all-y-equal-linear", "x,y\n" + "".join("%d,5\n" % i for i in range(10)), "any",
        extra=["--model", "linear"])
    fit("1e308", "x,y\n" + "".join("%d,%de306\n" % (i, i + 1) for i in range(10)))
    # y = -x is the power law a = -1, b = 1: a fit is right
    fit("negative-y-power", "x,y\n" + "".join("%d,%d\n" % (i + 1, -i - 1) for i in range(10)),
        "any", extra=["--model", "power"])
    fit("negative-x-power-all", "x,y\n" + "".join("%d,%d\n" % (-i - 1, i + 1) for i in range(10)),
        "any")
    fit("missing-x-column", xy, x="nope")
    fit("missing-y-column", xy, y="nope")
    fit("same-column-x-y", xy, "any", x="x", y="x")
    fit("duplicated-columns", "x,x,y\n" + "".join("%d,%d,%d\n" % (i, -i, 2 * i)
                                                  for i in range(10)))
    fit("model-bogus", xy, extra=["--model", "bogus"])
    fit("group-missing", xy, extra=["--group", "nope"])
    fit("group-one-group", "x,y,g\n" + "".join("%d,%d,a\n" % (i, 2 * i + 1) for i in range(10)),
        "any", extra=["--group", "g", "--model", "linear"])
    fit("group-singleton-groups", "x,y,g\n" + "".join("%d,%d,g%d\n" % (i, 2 * i + 1, i)
                                                      for i in range(10)),
        "any", extra=["--group", "g", "--model", "linear"])
    fit("bom", "\ufeff" + xy, "any")
    fit("semicolon", xy.replace(",", ";"))
    # calibrate: hostile grain folders (CSV and text files among the meshes, empty, broken)
    cal = lambda name, files, expect="fail", extra=(): C.append(Case(
        "csv", "calibrate-" + name, ["calibrate", "--grains", "g", "--target-sigma0", "20MPa",
                                     "--blocks", "20", "--max-rounds", "1", "--quiet",
                                     "--out", "cal"] + list(extra), files, expect))
    v, f = icosphere(0.5, 2)
    ok_mesh = stl_binary(v, f)
    cal("folder-of-csv-only", {"g/a.csv": col("strength_mpa", good)})
    cal("empty-folder", {"g/.keep": ""})
    cal("broken-mesh-among-good", {"g/a.stl": ok_mesh, "g/b.stl": ok_mesh[:500]})
    cal("nan-mesh", {"g/a.obj": obj_text([(float("nan"), 0, 0)] + v[1:], f)})
    cal("grains-is-a-file", {"g": ok_mesh})
    cal("grains-missing", {})
    cal("one-grain", {"g/a.stl": ok_mesh}, "any")
    return C


def fam_toml(ctx):
    C = []
    v, f = icosphere(0.5, 2)
    grain = stl_binary(v, f)

    def crush(name, toml, expect="fail", extra=("--blocks", "20"), timeout=None):
        C.append(Case("toml", "crush-" + name, ["crush", "g.stl", "--out", "cr", "--mesh-unit",
                                                "1mm", "--config", "c.toml"] + list(extra),
                      {"g.stl": grain, "c.toml": toml}, expect, timeout=timeout))

    crush("valid-flat", "n_blocks = 20\nseed = 3\n", "ok", extra=())
    crush("empty-file", "", "ok")
    for key, val in [
        ("density_kg_m3", "1e30"), ("density_kg_m3", "nan"), ("density_kg_m3", "-2650.0"),
        ("density_kg_m3", "0.0"), ("density_kg_m3", "inf"),
        ("platen_velocity_m_s", "1e30"), ("platen_velocity_m_s", "0.0"),
        ("platen_velocity_m_s", "-0.04"), ("platen_velocity_m_s", "nan"),
        ("timestep_safety", "1e-30"), ("timestep_safety", "0.0"), ("timestep_safety", "1e30"),
        ("ramp_time_s", "1e30"), ("ramp_time_s", "-1.0"), ("ramp_time_s", "nan"),
        ("lloyd_iterations", "4294967295"), ("lloyd_iterations", "-1"),
        ("lloyd_iterations", "18446744073709551616"),
        ("bond_modulus_pa", "-1.9e9"), ("block_modulus_pa", "0.0"), ("wall_modulus_pa", "nan"),
        ("bond_modulus_pa", "1e300"),
        ("bond_tensile_strength_pa", "-29e6"), ("bond_cohesion_pa", "nan"),
        ("bond_stiffness_ratio", "0.0"), ("block_stiffness_ratio", "-2.5"),
        ("friction", "-0.5"), ("friction", "nan"), ("friction", "1e30"),
        ("local_damping", "1.5"), ("local_damping", "-0.1"), ("local_damping", "nan"),
        ("bond_friction_angle_deg", "90.0"), ("bond_friction_angle_deg", "-10.0"),
        ("moment_factor", "-1.0"), ("moment_factor", "nan"),
        ("bond_radius_multiplier", "0.0"), ("bond_radius_multiplier", "1e30"),
        ("gravity_m_s2", "1e30"), ("gravity_m_s2", "nan"),
        ("drop_fraction", "2.0"), ("drop_fraction", "-0.3"), ("drop_fraction", "nan"),
        ("post_drop_closure_ratio", "-1.0"), ("max_closure_ratio", "0.0"),
        ("max_closure_ratio", "2.0"), ("max_closure_ratio", "nan"),
        ("max_steps", "0"), ("max_steps", "-1"), ("max_steps", "99999999999999999999"),
        ("record_every", "0"), ("vtk_every", "-5"), ("primary_fragment_ratio", "2.0"),
        ("split_largest_ratio", "nan"), ("loose_bond_ratio", "-1.0"),
        ("contact_margin_ratio", "1e30"), ("contact_margin_ratio", "-1.0"),
        ("min_bond_area_ratio", "2.0"), ("min_bond_area_ratio", "nan"),
        ("n_blocks", "0"), ("n_blocks", "1"), ("n_blocks", "-20"), ("n_blocks", "1000000000"),
        ("seed", "-1"), ("seed", "18446744073709551616"),
        ("bond_section", '"triangle"'), ("force_window_closure_ratio", "nan"),
    ]:
        nm = "%s-%s" % (key, val.replace('"', "").replace(".", "p"))
        extra = () if key == "n_blocks" else ("--blocks", "20")
        crush(nm, "%s = %s\n" % (key, val), extra=extra)
    crush("unknown-key", "n_blocks = 20\ndensty_kg_m3 = 2650.0\n")
    crush("wrong-type-string", 'density_kg_m3 = "dense"\n')
    crush("wrong-type-array", "density_kg_m3 = [2650.0]\n")
    crush("wrong-type-bool", "n_blocks = true\n", extra=())
    crush("wrong-type-float-for-int", "n_blocks = 20.5\n", extra=())
    crush("study-style-crush-section", "[crush]\nn_blocks = 20\n", "any", extra=())
    crush("cut-section-bad", "[cut]\nmax_depth = -1\n")
    crush("cut-section-huge-depth", "[cut]\nmax_depth = 4294967295\n")
    crush("cut-section-unknown-key", "[cut]\nbogus = 1\n")
    crush("syntax-unterminated-string", 'bond_section = "face\n')
    crush("syntax-duplicate-key", "n_blocks = 20\nn_blocks = 30\n", extra=())
    crush("syntax-binary-garbage", bytes(ctx.rng.randrange(256) for _ in range(2048)))
    crush("syntax-1MB-string", 'bond_section = "' + "f" * (1 << 20) + '"\n')
    crush("syntax-deep-nesting", "a = " + "[" * 10000 + "]" * 10000 + "\n")
    crush("syntax-deep-inline-tables", "a = " + "{b = " * 5000 + "1" + "}" * 5000 + "\n")
    crush("config-missing-file", None)
    del C[-1].files["c.toml"]
    crush("config-is-directory", None)
    C[-1].files["c.toml/x"] = "n_blocks = 20\n"
    del C[-1].files["c.toml"]
    # the same parameters through calibrate and convergence
    for name, toml in [("density-1e30", "density_kg_m3 = 1e30\n"),
                       ("ramp-1e30", "ramp_time_s = 1e30\n"),
                       ("lloyd-u32-max", "lloyd_iterations = 4294967295\n"),
                       ("unknown-key", "bogus = 1\n")]:
        C.append(Case("toml", "calibrate-" + name,
                      ["calibrate", "--grains", "g", "--target-sigma0", "20MPa", "--blocks", "20",
                       "--max-rounds", "1", "--quiet", "--config", "c.toml", "--out", "cal"],
                      {"g/a.stl": grain, "g/b.stl": stl_binary(*icosphere(0.6, 2)),
                       "c.toml": toml}))
        C.append(Case("toml", "convergence-" + name,
                      ["convergence", "g.stl", "--out", "cv", "--blocks", "20", "--seeds", "1",
                       "--sections", "face", "--quiet", "--config", "c.toml"],
                      {"g.stl": grain, "c.toml": toml}))
    # study configurations
    base_files = {"g3/a.stl": grain, "g3/b.stl": stl_binary(*icosphere(0.6, 2)),
                  "g3/c.stl": stl_binary(*icosphere(0.55, 2))}

    def study(name, toml, expect="fail", files=None, extra=()):
        fl = dict(base_files)
        fl["s.toml"] = toml
        fl.update(files or {})
        C.append(Case("toml", "study-" + name, ["study", "s.toml", "--out", "st", "--quiet"]
                      + list(extra), fl, expect))

    study("valid-meshes", STUDY_TOML, "ok")
    study("missing-volume-file", '[input]\nvolume = "nothere.tif"\n')
    study("missing-labels-file", '[input]\nlabels = "nothere.tif"\n[segment]\nmethod = "labels"\n')
    study("missing-meshes-folder", '[input]\nmeshes = "nodir"\nmesh_unit = "1mm"\n')
    # Unusable lab data: by design the study goes on and lists the item under "issues" (stdout
    # and report), so a clean refusal and a success are both accepted.
    study("missing-lab-peaks", STUDY_TOML + '[lab]\npeaks = "missing.csv"\n', "any")
    study("missing-lab-curves", STUDY_TOML + '[lab]\ncurves = "missing_dir"\n', "any")
    study("lab-peaks-nan", STUDY_TOML + '[lab]\npeaks = "lab.csv"\n', "any",
          files={"lab.csv": "d_mm,force_n\nnan,50\n1.2,60\n1.3,70\n"})
    study("lab-peaks-empty", STUDY_TOML + '[lab]\npeaks = "lab.csv"\n', "any",
          files={"lab.csv": ""})
    study("voxel-size-1e308", STUDY_TOML.replace('mesh_unit = "1mm"\n',
                                                 'mesh_unit = "1mm"\nvoxel_size = "1e308m"\n'))
    study("voxel-size-nan", STUDY_TOML.replace('mesh_unit = "1mm"\n',
                                               'mesh_unit = "1mm"\nvoxel_size = "nan"\n'))
    study("voxel-size-negative", STUDY_TOML.replace('mesh_unit = "1mm"\n',
                                                    'mesh_unit = "1mm"\nvoxel_size = "-20um"\n'))
    study("phantom-voxel-size-1e308", '[input]\nphantom_shape = "16x48x48"\nphantom_grains = 6\n'
          'phantom_voxel_size = "1e308"\n')
    study("phantom-shape-huge", '[input]\nphantom_shape = "4294967296x4294967296x8"\n')
    study("phantom-grains-huge", '[input]\nphantom_shape = "16x16x16"\n'
          'phantom_grains = 100000\n', "any")
    study("mesh-unit-bogus", STUDY_TOML.replace('"1mm"', '"1 parsec"'))
    study("mesh-unit-zero", STUDY_TOML.replace('"1mm"', '"0mm"'))
    study("mesh-scale-to-d-nan", STUDY_TOML.replace('mesh_unit = "1mm"\n',
                                                    'mesh_unit = "1mm"\nmesh_scale_to_d = "nan"\n'))
    study("raw-shape-without-dtype", '[input]\nvolume = "v.raw"\nraw_shape = "1x1x8"\n',
          files={"v.raw": bytes(8)})
    study("unknown-section", STUDY_TOML + "[bogus]\nx = 1\n")
    study("unknown-key-in-crush", STUDY_TOML + "bogus = 1\n")
    study("unknown-key-in-input", STUDY_TOML.replace("[input]\n", "[input]\nvolumee = \"x\"\n"))
    study("wrong-type", STUDY_TOML.replace("n_blocks = 20", 'n_blocks = "twenty"'))
    study("crush-density-1e30", STUDY_TOML + "density_kg_m3 = 1e30\n")
    study("crush-lloyd-u32-max", STUDY_TOML + "lloyd_iterations = 4294967295\n")
    study("crush-timestep-1e-30", STUDY_TOML + "timestep_safety = 1e-30\n")
    study("select-d-min-gt-max", STUDY_TOML.replace("d_max_mm = 10.0", "d_max_mm = -1.0"))
    study("select-nan", STUDY_TOML.replace("d_max_mm = 10.0", "d_max_mm = nan"))
    study("strength-estimator-bogus", STUDY_TOML + "[strength]\nestimator = \"bogus\"\n")
    study("strength-confidence-2", STUDY_TOML + "[strength]\nconfidence = 2.0\n")
    study("fractal-pitch-ratio-0", STUDY_TOML + "[fractal]\npitch_ratio = 0.0\n")
    study("fractal-pitch-ratio-1e-9", STUDY_TOML + "[fractal]\npitch_ratio = 1e-9\n")
    study("rate-sweep-velocity-1e30", STUDY_TOML + "[rate_sweep]\nvelocities_m_s = [1e30]\n")
    study("rate-sweep-velocity-1e-30", STUDY_TOML + "[rate_sweep]\nvelocities_m_s = [1e-30]\n")
    study("paraview-every-0", STUDY_TOML + "[paraview]\nlabels = [1]\nevery_steps = 0\n", "any")
    study("segment-median-huge", '[input]\nphantom_shape = "16x48x48"\nphantom_grains = 6\n'
          '[segment]\nmedian = 4294967295\n')
    study("segment-threshold-nan", '[input]\nphantom_shape = "16x48x48"\nphantom_grains = 6\n'
          '[segment]\nthreshold = "nan"\n')
    study("config-empty-toml-garbage", "[[[\n")
    study("config-is-binary", bytes(ctx.rng.randrange(256) for _ in range(1024)))
    C.append(Case("toml", "study-config-missing", ["study", "nothere.toml", "--out", "st",
                                                   "--quiet"], {}, "fail"))
    study("threads-0", STUDY_TOML, "any", extra=["--threads", "0"])
    return C


def fam_flags(ctx):
    C = []
    grey = ctx.copy("ph", "grey.tif")
    labels = ctx.copy("ph", "labels.tif")
    v, f = icosphere(0.5, 2)
    grain = stl_binary(v, f)
    strengths = ctx.copy("strengths.csv")

    def add(name, argv, files, expect="fail", **kw):
        C.append(Case("flags", name, argv, files, expect, **kw))

    # the global --memory-limit
    for val, exp in [("0", "fail"), ("lots", "fail"), ("1KiB", "fail"), ("-1", "fail"),
                     ("1e30", "fail"), ("99999999999999999999GiB", "fail"), ("", "fail"),
                     ("8 GiB", "any"), ("1KB", "fail"), ("100MB", "ok")]:
        add("memory-limit-%s-info" % (val.replace(" ", "_") or "empty"),
            ["--memory-limit", val, "info", "g.tif"], {"g.tif": grey}, exp)
    add("memory-limit-1KiB-segment", ["--memory-limit", "1KiB", "segment", "g.tif", "--out",
                                      "s.tif"], {"g.tif": grey})
    add("memory-limit-1KiB-measure", ["--memory-limit", "1KiB", "measure", "l.tif", "--out",
                                      "m.csv"], {"l.tif": labels})
    add("memory-limit-1KiB-phantom", ["--memory-limit", "1KiB", "phantom", "--out", "p",
                                      "--shape", "16x48x48", "--grains", "6"], {})
    add("memory-limit-1KiB-raw-mmap", ["--memory-limit", "1KiB", "info", "r.raw", "--shape",
                                       "16x48x48", "--dtype", "u16"],
        {"r.raw": ctx.copy("grey.raw")}, "any",
        note="a memory-mapped raw file allocates no voxel buffer")
    add("memory-limit-after-command", ["info", "g.tif", "--memory-limit", "1KiB"],
        {"g.tif": grey})
    # weibull
    add("weibull-bootstrap-1e9", ["weibull", "s.csv", "--ci-method", "bootstrap", "--bootstrap",
                                  "1000000000"], {"s.csv": strengths})
    add("weibull-bootstrap-u64-overflow", ["weibull", "s.csv", "--ci-method", "bootstrap",
                                           "--bootstrap", "18446744073709551616"],
        {"s.csv": strengths})
    add("weibull-seed-u64-overflow", ["weibull", "s.csv", "--seed", "18446744073709551616"],
        {"s.csv": strengths})
    add("weibull-seed-negative", ["weibull", "s.csv", "--seed=-1"], {"s.csv": strengths})
    add("weibull-seed-u64-max", ["weibull", "s.csv", "--ci-method", "bootstrap", "--bootstrap",
                                 "200", "--seed", "18446744073709551615"], {"s.csv": strengths},
        "ok")
    # crush
    cr = ["crush", "g.stl", "--out", "cr", "--mesh-unit", "1mm"]
    add("crush-threads-5000", cr + ["--blocks", "20", "--threads", "5000"], {"g.stl": grain},
        "any", rlimit_as=False, note="results do not depend on --threads: success is fine")
    add("crush-threads-0", cr + ["--blocks", "20", "--threads", "0"], {"g.stl": grain}, "any")
    add("crush-threads-u64-max", cr + ["--blocks", "20", "--threads", "18446744073709551615"],
        {"g.stl": grain}, rlimit_as=False)
    add("crush-blocks-0", cr + ["--blocks", "0"], {"g.stl": grain})
    add("crush-blocks-9", cr + ["--blocks", "9"], {"g.stl": grain})
    add("crush-blocks-1e9", cr + ["--blocks", "1000000000"], {"g.stl": grain})
    add("crush-blocks-negative", cr + ["--blocks=-5"], {"g.stl": grain})
    add("crush-seed-u64-overflow", cr + ["--blocks", "20", "--seed", "18446744073709551616"],
        {"g.stl": grain})
    add("crush-seed-u64-max", cr + ["--blocks", "20", "--seed", "18446744073709551615"],
        {"g.stl": grain}, "ok")
    for val, name in [("0", "0"), ("-1mm", "negative"), ("nan", "nan"), ("1e308m", "1e308m"),
                      ("inf", "inf"), ("1e-300m", "1e-300m"), ("1.5parsec", "parsec"),
                      ("1.5", "no-unit"), ("1000m", "1000m")]:
        add("crush-scale-to-d-" + name, cr + ["--blocks", "20", "--scale-to-d", val],
            {"g.stl": grain}, "any" if name == "no-unit" else "fail")
    for val, name in [("0mm", "0mm"), ("-1mm", "negative"), ("nan", "nan"), ("1parsec", "parsec"),
                      ("1e308m", "1e308m")]:
        add("crush-mesh-unit-" + name, ["crush", "g.stl", "--out", "cr", "--blocks", "20",
                                        "--mesh-unit", val], {"g.stl": grain})
    add("crush-section-bogus", cr + ["--blocks", "20", "--section", "bogus"], {"g.stl": grain})
    add("crush-smooth-nan", ["crush", "l.tif", "--label", "2", "--out", "cr", "--blocks", "20",
                             "--smooth", "nan"], {"l.tif": labels})
    add("crush-smooth-negative", ["crush", "l.tif", "--label", "2", "--out", "cr", "--blocks",
                                  "20", "--smooth=-1"], {"l.tif": labels})
    add("crush-smooth-1e30", ["crush", "l.tif", "--label", "2", "--out", "cr", "--blocks", "20",
                              "--smooth", "1e30"], {"l.tif": labels})
    add("crush-label-missing", ["crush", "l.tif", "--out", "cr", "--blocks", "20"],
        {"l.tif": labels})
    add("crush-label-0", ["crush", "l.tif", "--label", "0", "--out", "cr", "--blocks", "20"],
        {"l.tif": labels})
    add("crush-label-999", ["crush", "l.tif", "--label", "999", "--out", "cr", "--blocks", "20"],
        {"l.tif": labels})
    add("crush-label-on-grey", ["crush", "g.tif", "--label", "9000", "--out", "cr", "--blocks",
                                "20"], {"g.tif": grey}, "any")
    add("crush-label-on-mesh", cr + ["--blocks", "20", "--label", "3"], {"g.stl": grain}, "any")
    # phantom
    ph = ["phantom", "--out", "p"]
    add("phantom-grains-100000", ph + ["--shape", "16x16x16", "--grains", "100000"], {}, "any")
    add("phantom-shape-4294967296x4294967296x8", ph + ["--shape", "4294967296x4294967296x8"],
        {})
    add("phantom-shape-0x16x16", ph + ["--shape", "0x16x16"], {})
    add("phantom-shape-1x1x1", ph + ["--shape", "1x1x1", "--grains", "1"], {}, "any")
    add("phantom-shape-2000-cubed", ph + ["--shape", "2000x2000x2000"], {})
    add("phantom-grains-0", ph + ["--shape", "16x48x48", "--grains", "0"], {}, "any")
    add("phantom-seed-u64-overflow", ph + ["--shape", "16x48x48", "--grains", "6", "--seed",
                                           "18446744073709551616"], {})
    add("phantom-seed-negative", ph + ["--shape", "16x48x48", "--grains", "6", "--seed=-3"], {})
    for val, name in [("0", "0"), ("-20um", "negative"), ("nan", "nan"), ("inf", "inf"),
                      ("1e308", "1e308"), ("1e-300", "1e-300"), ("20parsec", "parsec"),
                      ("", "empty")]:
        add("phantom-voxel-size-" + name, ph + ["--shape", "16x48x48", "--grains", "6",
                                                "--voxel-size=" + val], {})
    for flag, val in [("--blur", "-1"), ("--blur", "nan"), ("--blur", "1e30"),
                      ("--noise", "nan"), ("--noise", "-0.1"), ("--noise", "1e300"),
                      ("--rings", "-1"), ("--rings", "nan"), ("--lobes", "2"),
                      ("--lobes", "nan"), ("--sizes", "2.0mm:1.2mm"), ("--sizes", "0mm:0mm"),
                      ("--sizes", "nan:1mm"), ("--sizes", "1mm"), ("--sizes", "1mm:1e308m"),
                      ("--packing", "bogus")]:
        add("phantom-%s-%s" % (flag.strip("-"), val.replace(":", "_")),
            ph + ["--shape", "16x48x48", "--grains", "6", flag + "=" + val], {})
    # --voxel-size on readers
    for val, name in [("0", "0"), ("-20um", "negative"), ("nan", "nan"), ("inf", "inf"),
                      ("1e308", "1e308"), ("1e-300", "1e-300"), ("20parsec", "parsec"),
                      ("20um,20um", "two-values"), ("1,2,3,4", "four-values"), ("", "empty"),
                      ("20um,nan,20um", "one-nan"), ("0x14", "hex")]:
        add("info-voxel-size-" + name, ["info", "g.tif", "--voxel-size=" + val],
            {"g.tif": grey})
    add("segment-voxel-size-nan", ["segment", "g.tif", "--out", "s.tif", "--voxel-size", "nan"],
        {"g.tif": grey})
    add("measure-voxel-size-negative", ["measure", "l.tif", "--out", "m.csv",
                                        "--voxel-size=-20um"], {"l.tif": labels})
    add("fractal-voxel-size-0", ["fractal", "l.tif", "--voxel-size", "0"], {"l.tif": labels})
    # fractal
    fr = lambda name, extra, exp="fail": add("fractal-" + name, ["fractal", "l.tif"] + extra,
                                             {"l.tif": labels}, exp)
    fr("sizes-1-2-100000000", ["--sizes", "1,2,100000000"], "any")
    fr("sizes-0", ["--sizes", "0,1,2"])
    fr("sizes-negative", ["--sizes", "1,-2,4"])
    fr("sizes-one", ["--sizes", "2"])
    fr("sizes-geom-1", ["--sizes", "geom:1"])
    fr("sizes-geom-1.0000001", ["--sizes", "geom:1.0000001"], "any")
    fr("sizes-geom-nan", ["--sizes", "geom:nan"])
    fr("sizes-geom-0.5", ["--sizes", "geom:0.5"])
    fr("sizes-u64-overflow", ["--sizes", "1,2,18446744073709551616"])
    fr("sizes-garbage", ["--sizes", "pow3"])
    fr("max-size-0", ["--max-size", "0"])
    fr("max-size-huge", ["--max-size", "18446744073709551615"], "any")
    fr("offsets-0", ["--offsets", "0"])
    fr("offsets-1e6", ["--offsets", "1000000"], "any")
    fr("fit-range-reversed", ["--fit-range", "16:2"])
    fr("fit-range-garbage", ["--fit-range", "a:b"])
    fr("normalise-0", ["--normalise", "0"])
    fr("normalise-1", ["--normalise", "1"])
    fr("normalise-1e6", ["--normalise", "1000000"])
    fr("mode-bogus", ["--mode", "bogus"])
    add("fractal-mesh-normalise-100000", ["fractal", "g.stl", "--normalise", "100000"],
        {"g.stl": grain})
    # measure
    me = lambda name, extra, exp="fail": add("measure-" + name, ["measure", "l.tif", "--out",
                                                                 "m.csv"] + extra,
                                             {"l.tif": labels}, exp)
    me("smooth-negative", ["--smooth=-1"])
    me("smooth-nan", ["--smooth", "nan"])
    me("smooth-1e30", ["--smooth", "1e30"])
    me("taubin-u32-max", ["--taubin", "4294967295"])
    me("normalise-0", ["--normalise", "0"])
    me("normalise-1e6", ["--normalise", "1000000"])
    me("mesh-format-bogus", ["--meshes", "mm", "--mesh-format", "bogus"])
    me("grey-shape-mismatch", ["--grey", "o.tif"])
    C[-1].files["o.tif"] = tiff_stack(8, 8, 2, bps=16)
    me("grey-missing", ["--grey", "nothere.tif"])
    add("measure-mesh-unit-0mm", ["measure", "g.stl", "--out", "m.csv", "--mesh-unit", "0mm"],
        {"g.stl": grain})
    add("measure-mesh-unit-nan", ["measure", "g.stl", "--out", "m.csv", "--mesh-unit", "nan"],
        {"g.stl": grain})
    add("measure-grey-volume-as-labels", ["measure", "g.tif", "--out", "m.csv", "--no-fd"],
        {"g.tif": grey}, "any", timeout=None,
        note="a u16 grey volume read as ~30,000 labels: refusing or measuring are both fine")
    # segment
    sg = lambda name, extra, exp="fail": add("segment-" + name, ["segment", "g.tif", "--out",
                                                                 "s.tif"] + extra,
                                             {"g.tif": grey}, exp)
    sg("median-size-0", ["--median-size", "0"], "any")
    sg("median-size-2", ["--median-size", "2"])
    sg("median-size-1000001", ["--median-size", "1000001"])
    sg("sigma-nan", ["--denoise", "gaussian", "--sigma", "nan"])
    sg("sigma-negative", ["--denoise", "gaussian", "--sigma=-1"])
    sg("sigma-1e30", ["--denoise", "gaussian", "--sigma", "1e30"])
    sg("bilateral-range-sigma-0", ["--denoise", "bilateral", "--range-sigma", "0"])
    sg("threshold-nan", ["--threshold", "nan"])
    # no solid left: the command warns and writes an empty label volume, or refuses
    sg("threshold-1e308", ["--threshold", "1e308"], "any")
    sg("threshold-garbage", ["--threshold", "bogus"])
    sg("iso-level-nan", ["--iso-level", "nan"])
    sg("iso-level-5", ["--iso-level", "5"])
    sg("connectivity-7", ["--connectivity", "7"])
    sg("h-negative", ["--h=-1"])
    sg("h-nan", ["--h", "nan"])
    sg("min-distance-0", ["--markers", "peaks", "--min-distance", "0"])
    sg("normalize-reversed", ["--normalize", "99:1"])
    sg("normalize-nan", ["--normalize", "nan:99"])
    sg("classes-0", ["--threshold", "multiotsu", "--classes", "0"])
    sg("classes-1000", ["--threshold", "multiotsu", "--classes", "1000"])
    sg("solid-class-9", ["--threshold", "multiotsu", "--classes", "3", "--solid-class", "9"])
    sg("compactness-nan", ["--compactness", "nan"])
    sg("merge-over-nan", ["--merge-over", "nan"])
    sg("opening-1e6", ["--opening", "1000000"], "any")
    sg("method-sam-no-checkpoint", ["--method", "sam"])
    sg("checkpoint-garbage", ["--method", "sam", "--checkpoint", "ck.pth"])
    C[-1].files["ck.pth"] = b"PK\x03\x04" + bytes(ctx.rng.randrange(256) for _ in range(2048))
    sg("fg-model-garbage", ["--fg-model", "m.json"])
    C[-1].files["m.json"] = '{"not": "a model"}'
    sg("seed-labels-shape-mismatch", ["--prompts", "seeds", "--seed-labels", "o.tif",
                                      "--method", "sam"])
    C[-1].files["o.tif"] = tiff_stack(8, 8, 2, bps=32)
    # stitch / score
    st = lambda name, extra, exp="fail": add("stitch-" + name, ["stitch", "l.tif", "--out",
                                                                "s.tif"] + extra,
                                             {"l.tif": labels}, exp)
    st("min-overlap-0", ["--min-overlap", "0"])
    st("min-overlap-2", ["--min-overlap", "2"])
    st("min-overlap-nan", ["--min-overlap", "nan"])
    st("max-gap-9", ["--max-gap", "9"])
    st("max-gap-u64-max", ["--max-gap", "18446744073709551615"])
    st("core-fraction-2", ["--refine", "--core-fraction", "2"])
    st("attach-fraction-nan", ["--attach-fraction", "nan"])
    st("min-z-0", ["--min-z", "0"], "any")
    add("stitch-grey-f32", ["stitch", "f.nrrd", "--out", "s.tif"],
        {"f.nrrd": nrrd(nrrd_fields(typ="float"), bytes(4 * 36864))})
    sc = lambda name, extra, files=None, exp="fail": add(
        "score-" + name, ["score", "l.tif", "m.tif"] + extra,
        dict({"l.tif": labels, "m.tif": labels}, **(files or {})), exp)
    sc("shape-mismatch", [], {"m.tif": tiff_stack(8, 8, 2, bps=32)})
    sc("slice-1000", ["--slice", "1000"])
    sc("gt-crop-reversed", ["--gt-crop", "5:1,0:10"])
    sc("gt-crop-past-end", ["--gt-crop", "0:100000,0:100000"])
    sc("gt-crop-garbage", ["--gt-crop", "a:b"])
    sc("mask-connectivity-5", ["--gt-mask", "--mask-connectivity", "5"])
    sc("gt-mask-and-labels", ["--gt-mask", "--gt-labels"])
    sc("pred-float", [], {"l.tif": nrrd(nrrd_fields(typ="float"), bytes(4 * 36864))})
    C[-1].argv = ["score", "l.nrrd", "m.tif"]
    C[-1].files["l.nrrd"] = C[-1].files.pop("l.tif")
    # calibrate
    v2, f2 = icosphere(0.6, 2)
    gfiles = {"g/a.stl": grain, "g/b.stl": stl_binary(v2, f2)}
    ca = lambda name, extra, exp="fail", target="20MPa": add(
        "calibrate-" + name, ["calibrate", "--grains", "g", "--target-sigma0", target, "--blocks",
                              "20", "--quiet", "--out", "cal"] + extra, gfiles, exp)
    ca("max-rounds-0", ["--max-rounds", "0"])
    ca("max-rounds-u64-max", ["--max-rounds", "18446744073709551615", "--tolerance", "1e-12"])
    for t in ["nan", "-1MPa", "0", "lots", "1e308", "inf", "20parsec"]:
        ca("target-" + t, ["--max-rounds", "1"], target=t)
    ca("tolerance-0", ["--max-rounds", "1", "--tolerance", "0"])
    ca("tolerance-nan", ["--max-rounds", "1", "--tolerance", "nan"])
    ca("tolerance-negative", ["--max-rounds", "1", "--tolerance=-1"])
    ca("diameter-bogus", ["--max-rounds", "1", "--diameter", "bogus"])
    ca("blocks-0", ["--max-rounds", "1", "--blocks", "0"])
    ca("mesh-unit-0mm", ["--max-rounds", "1", "--mesh-unit", "0mm"])
    ca("scale-to-d-nan", ["--max-rounds", "1", "--scale-to-d", "nan"])
    ca("threads-5000", ["--max-rounds", "1", "--threads", "5000"], "any")
    C[-1].rlimit_as = False
    # convergence
    cv = lambda name, extra, exp="fail": add(
        "convergence-" + name, ["convergence", "g.stl", "--out", "cv", "--quiet"] + extra,
        {"g.stl": grain}, exp)
    cv("blocks-0", ["--blocks", "0", "--seeds", "1", "--sections", "face"])
    cv("blocks-empty", ["--blocks", "", "--seeds", "1", "--sections", "face"])
    cv("blocks-garbage", ["--blocks", "20,a", "--seeds", "1", "--sections", "face"])
    cv("blocks-1e9", ["--blocks", "1000000000", "--seeds", "1", "--sections", "face"])
    cv("seeds-empty", ["--blocks", "20", "--seeds", "", "--sections", "face"])
    cv("seeds-overflow", ["--blocks", "20", "--seeds", "18446744073709551616",
                          "--sections", "face"])
    cv("sections-bogus", ["--blocks", "20", "--seeds", "1", "--sections", "bogus"])
    cv("scale-to-d-nan", ["--blocks", "20", "--seeds", "1", "--sections", "face",
                          "--scale-to-d", "nan"])
    cv("scale-to-d-0", ["--blocks", "20", "--seeds", "1", "--sections", "face",
                        "--scale-to-d", "0mm"])
    add("convergence-no-grains", ["convergence", "--out", "cv"], {})
    add("convergence-missing-grain", ["convergence", "nothere.stl", "--out", "cv", "--blocks",
                                      "20", "--seeds", "1", "--sections", "face"], {})
    # the CLI itself
    add("no-arguments", [], {})
    add("unknown-command", ["frobnicate"], {})
    add("unknown-flag", ["info", "g.tif", "--frobnicate"], {"g.tif": grey})
    add("missing-file", ["info", "nothere.tif"], {})
    add("file-is-directory", ["info", "d.tif"], {"d.tif/x": "x"})
    add("file-dev-null", ["info", "/dev/null"], {})
    add("file-unknown-extension", ["info", "x.qqq"], {"x.qqq": b"\0" * 100})
    add("file-no-extension-tiff", ["info", "x"], {"x": grey}, "any")
    add("file-name-with-newline", ["info", "a\nb.tif"], {"a\nb.tif": grey}, "ok")
    add("file-name-non-utf8", [os.fsdecode(b"info"), os.fsdecode(b"\xff\xfe.tif")],
        {os.fsdecode(b"\xff\xfe.tif"): grey}, "ok")
    add("slice-dir-mixed-sizes", ["info", "sl"], {
        "sl/z000.tif": tiff_stack(8, 8, 1), "sl/z001.tif": tiff_stack(9, 8, 1)})
    add("slice-dir-one-broken", ["info", "sl"], {
        "sl/z000.tif": tiff_stack(8, 8, 1), "sl/z001.tif": tiff_stack(8, 8, 1)[:20]})
    add("slice-dir-valid", ["info", "sl"], {
        "sl/z000.tif": tiff_stack(8, 8, 1), "sl/z001.tif": tiff_stack(8, 8, 1)}, "ok")
    add("slice-dir-empty", ["info", "sl"], {"sl/readme.txt": "nothing"})
    return C


def fam_dataloss(ctx):
    C = []
    grey = ctx.copy("ph", "grey.tif")
    labels = ctx.copy("ph", "labels.tif")
    raw = ctx.copy("grey.raw")
    rawf = ["--shape", "16x48x48", "--dtype", "u16", "--voxel-size", "20um"]
    v, f = icosphere(0.5, 2)
    grain = stl_binary(v, f)

    def add(name, argv, files, expect="fail", **kw):
        C.append(Case("dataloss", name, argv, files, expect, **kw))

    # output = input
    add("measure-out-is-labels", ["measure", "L.tif", "--out", "L.tif"], {"L.tif": labels})
    add("measure-out-is-grey", ["measure", "L.tif", "--grey", "G.tif", "--out", "G.tif"],
        {"L.tif": labels, "G.tif": grey})
    add("measure-meshes-dir-is-input", ["measure", "L.tif", "--out", "m.csv", "--meshes", "L.tif"],
        {"L.tif": labels})
    add("measure-mesh-input-overwritten-by-meshes", ["measure", "grain_1.stl", "--out", "m.csv",
                                                     "--meshes", ".", "--mesh-unit", "1mm"],
        {"grain_1.stl": grain}, "any",
        note="writing grain_1.stl into the input's folder must not replace the input")
    add("segment-out-is-input", ["segment", "G.tif", "--out", "G.tif"], {"G.tif": grey})
    add("segment-summary-is-input", ["segment", "G.tif", "--out", "s.tif", "--summary", "G.tif"],
        {"G.tif": grey})
    add("segment-out-is-input-nrrd", ["segment", "G.nrrd", "--out", "G.nrrd"],
        {"G.nrrd": ctx.copy("grey.nrrd")})
    add("convert-raw-to-itself", ["convert", "x.raw", "x.raw"] + rawf, {"x.raw": raw})
    add("convert-raw-to-itself-big-endian-out", ["convert", "x.raw", "x.raw", "--out-endian",
                                                 "big"] + rawf, {"x.raw": raw})
    add("convert-raw-to-itself-dot-slash", ["convert", "x.raw", "./x.raw"] + rawf, {"x.raw": raw})
    add("convert-raw-to-itself-via-parent", ["convert", "x.raw", "sub/../x.raw"] + rawf,
        {"x.raw": raw, "sub/.keep": ""})
    add("convert-raw-to-itself-absolute", ["convert", "x.raw", "ABS/x.raw"] + rawf, {"x.raw": raw})
    add("convert-tif-to-itself", ["convert", "G.tif", "G.tif"], {"G.tif": grey})
    add("convert-nrrd-to-itself", ["convert", "G.nrrd", "G.nrrd"], {"G.nrrd": ctx.copy("grey.nrrd")})
    add("convert-nii-gz-to-itself", ["convert", "G.nii.gz", "G.nii.gz"],
        {"G.nii.gz": ctx.copy("grey.nii.gz")})
    add("convert-nii-to-itself", ["convert", "G.nii", "G.nii"], {"G.nii": ctx.copy("grey.nii")})
    add("stitch-out-is-input", ["stitch", "L.tif", "--out", "L.tif"], {"L.tif": labels})
    add("stitch-out-is-input-raw", ["stitch", "L.raw", "--out", "L.raw", "--shape", "16x48x48",
                                    "--dtype", "u32"],
        {"L.raw": ctx.read("labels.nii")[352:]})
    # symbolic links to the input
    add("segment-out-symlink-to-input", ["segment", "G.tif", "--out", "link.tif"],
        {"G.tif": grey, "link.tif": Link("G.tif")})
    add("convert-raw-out-symlink-to-input", ["convert", "x.raw", "link.raw"] + rawf,
        {"x.raw": raw, "link.raw": Link("x.raw")})
    add("convert-tif-out-symlink-to-input", ["convert", "G.tif", "link.tif"],
        {"G.tif": grey, "link.tif": Link("G.tif")})
    add("measure-out-symlink-to-input", ["measure", "L.tif", "--out", "link.csv"],
        {"L.tif": labels, "link.csv": Link("L.tif")})
    add("stitch-out-symlink-to-input", ["stitch", "L.tif", "--out", "link.tif"],
        {"L.tif": labels, "link.tif": Link("L.tif")})
    add("input-via-symlink-out-is-target", ["convert", "link.tif", "G.tif"],
        {"G.tif": grey, "link.tif": Link("G.tif")})
    add("symlinked-dir-out", ["convert", "x.raw", "d/x.raw"] + rawf,
        {"x.raw": raw, "d": Link(".")})
    # a hard link: writing through it in place would change the input; replacing it is fine
    add("convert-raw-out-hardlink-to-input", ["convert", "x.raw", "h.raw"] + rawf,
        {"x.raw": raw, "h.raw": HardLink("x.raw")}, "any")
    add("segment-out-hardlink-to-input", ["segment", "G.tif", "--out", "h.tif"],
        {"G.tif": grey, "h.tif": HardLink("G.tif")}, "any")
    # output folders that are input files or hold them
    add("crush-out-is-mesh-file", ["crush", "g.stl", "--out", "g.stl", "--mesh-unit", "1mm",
                                   "--blocks", "20"], {"g.stl": grain})
    add("crush-out-is-input-folder", ["crush", "d/g.stl", "--out", "d", "--mesh-unit", "1mm",
                                      "--blocks", "20"], {"d/g.stl": grain}, "any")
    add("crush-config-in-out-folder", ["crush", "g.stl", "--out", "d", "--mesh-unit", "1mm",
                                       "--blocks", "20", "--config", "d/summary.json"],
        {"g.stl": grain, "d/summary.json": "n_blocks = 20\n"}, "any",
        note="a configuration named like an output, inside --out")
    add("convergence-out-is-grain", ["convergence", "g.stl", "--out", "g.stl", "--blocks", "20",
                                     "--seeds", "1", "--sections", "face", "--quiet"],
        {"g.stl": grain})
    add("calibrate-out-is-grains-folder", ["calibrate", "--grains", "g", "--target-sigma0",
                                           "20MPa", "--blocks", "20", "--max-rounds", "1",
                                           "--quiet", "--out", "g"],
        {"g/a.stl": grain, "g/b.stl": stl_binary(*icosphere(0.6, 2))}, "any")
    add("calibrate-out-is-config", ["calibrate", "--grains", "g", "--target-sigma0", "20MPa",
                                    "--blocks", "20", "--max-rounds", "1", "--quiet", "--config",
                                    "c.toml", "--out", "c.toml"],
        {"g/a.stl": grain, "g/b.stl": stl_binary(*icosphere(0.6, 2)), "c.toml": "n_blocks = 20\n"})
    add("study-out-is-config", ["study", "s.toml", "--out", "s.toml", "--quiet"],
        {"s.toml": STUDY_TOML, "g3/a.stl": grain, "g3/b.stl": stl_binary(*icosphere(0.6, 2))})
    add("study-out-is-meshes-folder", ["study", "s.toml", "--out", "g3", "--quiet"],
        {"s.toml": STUDY_TOML, "g3/a.stl": grain, "g3/b.stl": stl_binary(*icosphere(0.6, 2)),
         "g3/c.stl": stl_binary(*icosphere(0.55, 2))}, "any")
    add("study-out-holds-config-named-config", ["study", "st/config.toml", "--out", "st",
                                                "--quiet"],
        {"st/config.toml": STUDY_TOML, "g3/a.stl": grain,
         "g3/b.stl": stl_binary(*icosphere(0.6, 2))}, "any",
        note="the study writes config.toml into --out: the input of that name must survive")
    add("score-pred-is-gt", ["score", "L.tif", "L.tif"], {"L.tif": labels}, "ok")
    add("fractal-on-output-folder", ["fractal", "L.tif"], {"L.tif": labels}, "ok")
    return C


def fam_control(ctx):
    C = []
    v, f = icosphere(0.5, 2)
    grain = stl_binary(v, f)
    s = ctx.p

    def add(name, argv, files, expect="ok", **kw):
        C.append(Case("control", name, argv, files, expect, **kw))

    vols = {"tif": "ph/grey.tif", "plain-tif": "plain.tif", "nrrd": "grey.nrrd",
            "nrrd-raw": "grey_raw.nrrd", "nii": "grey.nii", "nii-gz": "grey.nii.gz"}
    for k, rel in vols.items():
        fn = "g" + {"tif": ".tif", "plain-tif": ".tif", "nrrd": ".nrrd", "nrrd-raw": ".nrrd",
                    "nii": ".nii", "nii-gz": ".nii.gz"}[k]
        add("info-" + k, ["info", fn], {fn: ctx.copy(rel)})
        add("info-json-" + k, ["info", fn, "--json"], {fn: ctx.copy(rel)})
        add("segment-" + k, ["segment", fn, "--out", "seg.tif"], {fn: ctx.copy(rel)})
    add("info-raw", ["info", "g.raw", "--shape", "16x48x48", "--dtype", "u16", "--voxel-size",
                     "20um"], {"g.raw": ctx.copy("grey.raw")})
    for src, dst, extra in [("g.tif", "o.nrrd", []), ("g.tif", "o.nii.gz", []),
                            ("g.tif", "o.nii", []), ("g.tif", "o.raw", []),
                            ("g.tif", "o.tif", ["--compression", "lzw"]),
                            ("g.tif", "o.tif", ["--compression", "deflate"]),
                            ("g.tif", "o.nrrd", ["--nrrd-raw"]),
                            ("g.tif", "o.raw", ["--out-endian", "big"])]:
        add("convert-%s-to-%s%s" % (src, dst, "".join(extra).replace("--", "-")),
            ["convert", src, dst] + extra, {src: ctx.copy("ph", "grey.tif")})
    add("convert-nii-to-tif", ["convert", "g.nii", "o.tif"], {"g.nii": ctx.copy("grey.nii")})
    add("convert-nrrd-to-nii", ["convert", "g.nrrd", "o.nii"], {"g.nrrd": ctx.copy("grey.nrrd")})
    add("convert-raw-to-nrrd", ["convert", "g.raw", "o.nrrd", "--shape", "16x48x48", "--dtype",
                                "u16", "--voxel-size", "20um"], {"g.raw": ctx.copy("grey.raw")})
    for k, rel, fn in [("tif", "ph/labels.tif", "l.tif"), ("nrrd", "labels.nrrd", "l.nrrd"),
                       ("nii", "labels.nii", "l.nii"), ("plain-tif", "labels_plain.tif", "l.tif")]:
        add("measure-labels-" + k, ["measure", fn, "--out", "m.csv"], {fn: ctx.copy(rel)})
        add("fractal-labels-" + k, ["fractal", fn], {fn: ctx.copy(rel)})
    add("measure-labels-grey-meshes", ["measure", "l.tif", "--grey", "g.tif", "--out", "m.csv",
                                       "--meshes", "mm", "--mesh-format", "ply"],
        {"l.tif": ctx.copy("ph", "labels.tif"), "g.tif": ctx.copy("ph", "grey.tif")})
    add("measure-labels-ellipsoid-normalise", ["measure", "l.tif", "--out", "m.csv", "--axes",
                                               "ellipsoid", "--normalise", "32"],
        {"l.tif": ctx.copy("ph", "labels.tif")})
    for kind in MESH_WRITERS:
        fn = "ico" + MESH_EXT[kind]
        add("measure-mesh-" + kind, ["measure", fn, "--out", "m.csv", "--mesh-unit", "1mm"],
            {fn: ctx.copy("meshes", "ico_%s%s" % (kind, MESH_EXT[kind]))})
        add("fractal-mesh-" + kind, ["fractal", fn],
            {fn: ctx.copy("meshes", "ico_%s%s" % (kind, MESH_EXT[kind]))})
        add("measure-cube-" + kind, ["measure", "c" + MESH_EXT[kind], "--out", "m.csv",
                                     "--mesh-unit", "1mm"],
            {"c" + MESH_EXT[kind]: ctx.copy("meshes", "cube_%s%s" % (kind, MESH_EXT[kind]))})
    add("measure-phantom-mesh", ["measure", "grain_2.stl", "--out", "m.csv"],
        {"grain_2.stl": ctx.copy("vmeshes", "grain_2.stl")})
    add("crush-mesh-stl", ["crush", "g.stl", "--out", "cr", "--mesh-unit", "1mm", "--blocks",
                           "20"], {"g.stl": grain})
    add("crush-mesh-obj-scale-to-d", ["crush", "g.obj", "--out", "cr", "--scale-to-d", "1.5mm",
                                      "--blocks", "20", "--json"],
        {"g.obj": ctx.copy("meshes", "ico_obj.obj")})
    add("crush-mesh-ply-pfc", ["crush", "g.ply", "--out", "cr", "--mesh-unit", "1mm", "--blocks",
                               "20", "--section", "pfc"],
        {"g.ply": ctx.copy("meshes", "ico_bply.ply")})
    add("crush-label-volume", ["crush", "l.tif", "--label", "2", "--out", "cr", "--blocks", "20"],
        {"l.tif": ctx.copy("ph", "labels.tif")})
    add("crush-config", ["crush", "g.stl", "--out", "cr", "--mesh-unit", "1mm", "--config",
                         "c.toml"], {"g.stl": grain, "c.toml": ctx.copy("crush.toml")})
    add("stitch-labels", ["stitch", "l.tif", "--out", "s.tif"], {"l.tif": ctx.copy("ph",
                                                                                   "labels.tif")})
    add("stitch-labels-refine", ["stitch", "l.tif", "--out", "s.nrrd", "--refine"],
        {"l.tif": ctx.copy("ph", "labels.tif")})
    add("score-labels", ["score", "l.tif", "gt.tif"],
        {"l.tif": ctx.copy("ph", "labels.tif"), "gt.tif": ctx.copy("labels_plain.tif")})
    add("score-labels-json-slice", ["score", "l.tif", "gt.tif", "--slice", "8", "--json"],
        {"l.tif": ctx.copy("ph", "labels.tif"), "gt.tif": ctx.copy("labels_plain.tif")})
    add("weibull-strengths", ["weibull", "s.csv"], {"s.csv": ctx.copy("strengths.csv")},
        bad_stdout=NAN_RE)
    add("weibull-lsq-bootstrap", ["weibull", "s.csv", "--method", "lsq", "--bootstrap", "200"],
        {"s.csv": ctx.copy("strengths.csv")}, bad_stdout=NAN_RE)
    add("weibull-lab-jaeger", ["weibull", "lab.csv", "--json"], {"lab.csv": ctx.copy("lab.csv")})
    add("fit-all", ["fit", "f.csv", "--x", "x", "--y", "y"], {"f.csv": ctx.copy("fit.csv")})
    add("fit-group", ["fit", "f.csv", "--x", "x", "--y", "y", "--group", "g", "--model", "linear"],
        {"f.csv": ctx.copy("fit.csv")})
    add("phantom-tiny", ["phantom", "--out", "p", "--shape", "8x24x24", "--grains", "3"], {})
    add("phantom-sparse-json", ["phantom", "--out", "p", "--shape", "16x32x32", "--grains", "4",
                                "--packing", "sparse", "--json"], {})
    add("calibrate-tiny", ["calibrate", "--grains", "g", "--target-sigma0", "20MPa", "--blocks",
                           "20", "--max-rounds", "4", "--tolerance", "0.2", "--quiet", "--out",
                           "cal"],
        {"g": ctx.copy("g3")})
    add("convergence-tiny", ["convergence", "g.stl", "--out", "cv", "--blocks", "20,30",
                             "--seeds", "1", "--sections", "face", "--quiet"], {"g.stl": grain})
    add("study-meshes", ["study", "s.toml", "--out", "st", "--quiet"],
        {"s.toml": ctx.copy("study.toml"), "g3": ctx.copy("g3")})
    add("study-print-config", ["study", "--print-config"], {})
    add("help", ["--help"], {})
    add("version", ["--version"], {})
    add("memory-limit-1GiB-info", ["--memory-limit", "1GiB", "info", "g.tif"],
        {"g.tif": ctx.copy("ph", "grey.tif")})
    return C


# --------------------------------------------------------------------------------------
# Main

BUILDERS = []  # filled at the end of the file: (family, builder)


def print_table(results, file=sys.stdout):
    counts = collections.OrderedDict()
    for fam in FAMILIES:
        counts[fam] = collections.Counter()
    for r in results:
        counts[r["family"]][r["class"]] += 1
    used = CLASSES  # every class, so that tables of two runs line up
    head = "%-10s" % "family" + "".join(" %s" % c for c in used) + "%*s" % (7, "total")
    print(head, file=file)
    tot = collections.Counter()
    for fam, c in counts.items():
        n = sum(c.values())
        if not n:
            continue
        tot.update(c)
        print("%-10s" % fam + "".join(" %*d" % (len(k), c[k]) for k in used) + "%*d" % (7, n),
              file=file)
    print("%-10s" % "total" + "".join(" %*d" % (len(k), tot[k]) for k in used)
          + "%*d" % (7, sum(tot.values())), file=file)
    return counts, tot


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", required=True, help="the grainbreak binary")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per run (hang)")
    ap.add_argument("--jobs", type=int, default=2, help="runs at the same time")
    ap.add_argument("--filter", default="", help="only cases whose family/name contains this")
    ap.add_argument("--out", default="bench/out/hostile", help="folder for results.csv/json")
    ap.add_argument("--seed", type=int, default=16, help="random.Random seed of the crafted files")
    ap.add_argument("--rlimit-as-mib", type=int, default=8192,
                    help="address-space limit of each run, MiB (0 = none); protects the "
                         "machine from a run that really fills memory")
    ap.add_argument("--rlimit-fsize-mib", type=int, default=4096,
                    help="largest file a run may write, MiB (0 = none)")
    ap.add_argument("--keep", action="store_true",
                    help="keep every case folder (default: only the non-clean ones)")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    args = ap.parse_args()
    args.bin = os.path.abspath(args.bin)
    if not os.access(args.bin, os.X_OK):
        print("error: %s is not an executable" % args.bin, file=sys.stderr)
        return 2

    print("seed %d" % args.seed)
    rng = random.Random(args.seed)
    workroot = tempfile.mkdtemp(prefix="gb-hostile-")
    print("work folder %s" % workroot)
    seed_dir = make_seeds(args.bin, workroot, rng)
    ctx = Ctx(seed_dir, rng)
    cases = []
    for fam, build in BUILDERS:
        cs = build(ctx)
        cases += cs
    names = set()
    for c in cases:
        key = c.family + "/" + c.name
        if key in names:
            raise SystemExit("duplicate case %s" % key)
        names.add(key)
    total_built = len(cases)
    if args.filter:
        cases = [c for c in cases if args.filter in c.family + "/" + c.name]
    if args.list:
        for c in cases:
            print("%-9s %-50s %-4s %s" % (c.family, c.name, c.expect,
                                           " ".join(shlex_quote(a) for a in c.argv)))
        print("%d cases (%d built)" % (len(cases), total_built))
        shutil.rmtree(workroot, ignore_errors=True)
        return 0
    print("%d cases (%d built), %d jobs, timeout %.0f s, binary %s" % (
        len(cases), total_built, args.jobs, args.timeout, args.bin))
    sys.stdout.flush()

    results = []
    lock = threading.Lock()
    t0 = time.monotonic()

    def job(case):
        try:
            r = run_case(case, args, workroot)
        except Exception as e:  # a sweep bug, not a CLI outcome
            r = {"family": case.family, "case": case.name, "class": "unclear-error",
                 "rc": "", "seconds": 0, "stderr": "sweep error: %r" % (e,),
                 "expect": case.expect, "argv": " ".join(case.argv)}
        with lock:
            results.append(r)
            mark = "" if r["class"] in ("clean-error", "ok-expected") else "  <<<"
            print("[%4d/%d %6.1fs] %-15s %-9s %s (%.2fs)%s" % (
                len(results), len(cases), time.monotonic() - t0, r["class"], r["family"],
                r["case"], r["seconds"], mark))
            sys.stdout.flush()
        return r

    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as ex:
        list(ex.map(job, cases))
    wall = time.monotonic() - t0
    order = {(c.family, c.name): i for i, c in enumerate(cases)}
    results.sort(key=lambda r: order[(r["family"], r["case"])])

    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "results.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["family", "case", "class", "rc", "seconds", "first_stderr_line", "expect",
                    "argv"])
        for r in results:
            w.writerow([r["family"], r["case"], r["class"], r["rc"], r["seconds"], r["stderr"],
                        r["expect"], r["argv"]])
    print()
    counts, tot = print_table(results)
    bad = [r for r in results if r["class"] in BAD_CLASSES]
    summary = {
        "seed": args.seed,
        "binary": args.bin,
        "timeout_s": args.timeout,
        "jobs": args.jobs,
        "filter": args.filter,
        "rlimit_as_mib": args.rlimit_as_mib,
        "runs": len(results),
        "wall_s": round(wall, 1),
        "totals": {k: tot[k] for k in CLASSES},
        "by_family": {f: {k: c[k] for k in CLASSES if c[k]} for f, c in counts.items()
                      if sum(c.values())},
        "non_clean": [{k: r[k] for k in ("family", "case", "class", "rc", "stderr", "argv")}
                      for r in bad],
    }
    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump(summary, f, indent=2)
        f.write("\n")
    if bad:
        print("\nnon-clean runs:")
        for r in bad:
            print("  %-15s %s/%s rc=%s: %s" % (r["class"], r["family"], r["case"], r["rc"],
                                              r["stderr"]))
    print("\n%d runs in %.0f s; results in %s" % (len(results), wall, args.out))
    if bad or args.keep:
        print("case folders%s in %s" % ("" if args.keep else " of the non-clean runs", workroot))
    if not bad and not args.keep:
        shutil.rmtree(workroot, ignore_errors=True)
    return 1 if bad else 0


def fam_zarr(ctx):
    """Zarr folders (issue 19): a valid uncompressed v3 array and its corruptions, OME-Zarr
    groups with bad paths or scales, and the sharded-study flags."""
    import json as _json
    C = []

    def meta(**over):
        m = {"zarr_format": 3, "node_type": "array", "shape": [2, 4, 4], "data_type": "uint16",
             "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [2, 4, 4]}},
             "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
             "fill_value": 0, "codecs": [{"name": "bytes", "configuration": {"endian": "little"}}]}
        m.update(over)
        return _json.dumps(m)

    chunk = struct.pack("<32H", *range(32))

    def add(name, files, expect="fail", argv=None):
        C.append(Case("zarr", name, argv or ["info", "x.zarr"], files, expect))

    ok = {"x.zarr/zarr.json": meta(), "x.zarr/c/0/0/0": chunk}
    add("valid-array", ok, "ok")
    add("valid-convert-to-tiff", ok, "ok", ["convert", "x.zarr", "out.tif"])
    add("chunk-truncated", {**ok, "x.zarr/c/0/0/0": chunk[:31]})
    add("chunk-too-long", {**ok, "x.zarr/c/0/0/0": chunk + b"xx"})
    add("metadata-not-json", {**ok, "x.zarr/zarr.json": "{not json"})
    add("metadata-empty", {**ok, "x.zarr/zarr.json": ""})
    add("shape-huge", {**ok, "x.zarr/zarr.json": meta(shape=[1000000, 1000000, 1000000])})
    add("shape-u64-max", {**ok, "x.zarr/zarr.json": meta(shape=[18446744073709551615, 4, 4])})
    add("shape-negative", {**ok, "x.zarr/zarr.json": meta(shape=[-2, 4, 4])})
    add("shape-strings", {**ok, "x.zarr/zarr.json": meta(shape=["2", "4", "4"])})
    add("shape-4d", {**ok, "x.zarr/zarr.json": meta(shape=[2, 2, 4, 4], chunk_grid={"name": "regular", "configuration": {"chunk_shape": [2, 2, 4, 4]}})})
    add("shape-1d", {**ok, "x.zarr/zarr.json": meta(shape=[32], chunk_grid={"name": "regular", "configuration": {"chunk_shape": [32]}})})
    add("chunk-shape-zero", {**ok, "x.zarr/zarr.json": meta(chunk_grid={"name": "regular", "configuration": {"chunk_shape": [0, 4, 4]}})})
    add("chunk-shape-mismatch-rank", {**ok, "x.zarr/zarr.json": meta(chunk_grid={"name": "regular", "configuration": {"chunk_shape": [4, 4]}})})
    add("dtype-int64", {**ok, "x.zarr/zarr.json": meta(data_type="int64")})
    add("dtype-unknown", {**ok, "x.zarr/zarr.json": meta(data_type="quaternion")})
    add("codec-unknown", {**ok, "x.zarr/zarr.json": meta(codecs=[{"name": "bytes", "configuration": {"endian": "little"}}, {"name": "mystery"}])})
    add("zstd-garbage-chunk", {**ok, "x.zarr/zarr.json": meta(codecs=[{"name": "bytes", "configuration": {"endian": "little"}}, {"name": "zstd", "configuration": {"level": 3, "checksum": False}}])})
    add("missing-chunk-is-fill", {"x.zarr/zarr.json": meta()}, "any")
    add("empty-folder", {"x.zarr/.keep": b""})

    def group(ms):
        return _json.dumps({"zarr_format": 3, "node_type": "group", "attributes": {"ome": {"version": "0.5", "multiscales": ms}}})

    def ms(path="0", scale=(20.0, 20.0, 20.0), unit="micrometer"):
        return [{"axes": [{"name": n, "type": "space", "unit": unit} for n in "zyx"],
                 "datasets": [{"path": path, "coordinateTransformations": [{"type": "scale", "scale": list(scale)}]}]}]

    arr = {"x.zarr/0/zarr.json": meta(), "x.zarr/0/c/0/0/0": chunk}
    add("ome-valid", {"x.zarr/zarr.json": group(ms()), **arr}, "ok")
    add("ome-no-multiscales", {"x.zarr/zarr.json": _json.dumps({"zarr_format": 3, "node_type": "group", "attributes": {}}), **arr})
    add("ome-path-missing", {"x.zarr/zarr.json": group(ms(path="9")), **arr})
    add("ome-path-escape", {"x.zarr/zarr.json": group(ms(path="../../../etc")), **arr})
    add("ome-scale-zero", {"x.zarr/zarr.json": group(ms(scale=(0.0, 20.0, 20.0))), **arr})
    add("ome-scale-negative", {"x.zarr/zarr.json": group(ms(scale=(-20.0, 20.0, 20.0))), **arr})
    add("ome-scale-huge", {"x.zarr/zarr.json": group(ms(scale=(1e300, 20.0, 20.0))), **arr})
    add("ome-scale-short", {"x.zarr/zarr.json": group(ms(scale=(20.0,))), **arr}, "any")
    add("ome-unit-unknown", {"x.zarr/zarr.json": group(ms(unit="parsec")), **arr}, "any")
    add("ome-multiscales-not-list", {"x.zarr/zarr.json": _json.dumps({"zarr_format": 3, "node_type": "group", "attributes": {"ome": {"multiscales": 7}}}), **arr})
    # sharded studies
    add("study-shards-zero", {"s.toml": ""}, "fail", ["study", "s.toml", "--out", "st", "--shards", "0", "--quiet"])
    add("study-run-shard-unplanned", {"d/.keep": b""}, "fail", ["study", "d", "--run-shard", "0", "--quiet"])
    add("study-merge-unplanned", {"d/.keep": b""}, "fail", ["study", "d", "--merge", "--quiet"])
    add("study-run-shard-out-of-range", {"d/shards.json": '{"n_shards": 2}', "d/config.toml": ""}, "fail", ["study", "d", "--run-shard", "5", "--quiet"])
    add("study-shards-json-garbage", {"d/shards.json": "{{{", "d/config.toml": ""}, "fail", ["study", "d", "--run-shard", "0", "--quiet"])
    add("study-grains-cache-garbage", {"d/shards.json": '{"n_shards": 1}', "d/config.toml": "", "d/shards/grains.json": "[1,2"}, "fail", ["study", "d", "--run-shard", "0", "--quiet"])
    return C


BUILDERS += [
    ("tiff", fam_tiff),
    ("nrrd", fam_nrrd),
    ("nifti", fam_nifti),
    ("raw", fam_raw),
    ("mesh", fam_mesh),
    ("csv", fam_csv),
    ("toml", fam_toml),
    ("zarr", fam_zarr),
    ("flags", fam_flags),
    ("dataloss", fam_dataloss),
    ("control", fam_control),
]

if __name__ == "__main__":
    sys.exit(main())
