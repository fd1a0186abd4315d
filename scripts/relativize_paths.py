#!/usr/bin/env python3
"""Rewrites a run's records in place so that they name files by relative
paths instead of the absolute ones of the machine that made them; nothing
else in them changes (docs/RELIABILITY.md, "Runs that move").

    scripts/relativize_paths.py [--old-root DIR] [--skip PATH]... [--check] [PATH ...]

PATH: files or directories to rewrite (default: every file git tracks).
Records made in the checkout at --old-root (default: this checkout's own
directory) name it and its siblings (`/work/main/...`, `/work/shared/...`);
those paths are mapped onto this checkout and its parent, then written
relative to the record:

- RUN/robots.json: each robot `{"path", "sha256"}`, the path relative to the
  run directory, the sha256 of the file found there (left out when it is
  not: e.g. runs/testset/, which `scripts/reproduce.sh` makes);
- RUN/peft.json: `base`, and the prefix directory (given relative to the
  working directory, the repository root, in a record from before) relative
  to the run directory; adapter_config.json: the base relative to its
  directory; testset.json: `holdout`, `train` and `source` relative to it;
- checkpoints (*.safetensors): metadata `morphadapt.robots`, `.base` and the
  prefix directory in `.peft`, relative to the run directory (the one above
  `checkpoints/`, or `run/` beside an exported base); the header is written
  again with the same tensor entries and the tensor bytes are copied as
  they are (checked);
- output of a command captured in a file (a demo's `--json`) and `command`
  strings: paths relative to the repository root, where they were run.

Runs whose RUN/.lock names a live process are skipped (a training writes
them), as is every path under a --skip. --check rewrites nothing and exits
1 when something would change. Files are written atomically.
"""
import argparse
import hashlib
import json
import os
import struct
import subprocess
import sys

ROOT = os.path.realpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


class Mapper:
    def __init__(self, old_root):
        self.old_root = os.path.normpath(old_root)
        self.old_parent = os.path.dirname(self.old_root)
        self.parent = os.path.dirname(ROOT)

    def here(self, p):
        """An absolute path of the old machine as a path on this one."""
        p = os.path.normpath(p)
        for old, new in ((self.old_root, ROOT), (self.old_parent, self.parent)):
            if p == old or p.startswith(old + os.sep):
                return new + p[len(old):]
        return p

    def rel(self, p, start):
        """An absolute (old) path relative to the directory `start` (here)."""
        return os.path.relpath(self.here(p), start)

    def known(self, p):
        """Whether the absolute path `p` is one this mapping rewrites."""
        p = os.path.normpath(p)
        return p.startswith(self.old_parent + os.sep)


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_atomic(path, data):
    tmp = os.path.join(os.path.dirname(path) or ".", f".{os.path.basename(path)}.relativize{os.getpid()}")
    mode = os.stat(path).st_mode
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.chmod(tmp, mode)
    os.replace(tmp, path)


def pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return True


def live_run(path):
    """The run directory above `path` whose .lock names a live process."""
    d = os.path.dirname(os.path.realpath(path))
    while True:
        lock = os.path.join(d, ".lock")
        if os.path.isfile(lock):
            try:
                pid = int(open(lock).read().split()[0])
            except (ValueError, IndexError, OSError):
                pid = None
            if pid is not None and pid_alive(pid):
                return d
        if d == os.path.dirname(d):
            return None
        d = os.path.dirname(d)


def robot_entries(items, run, m, where):
    """robots.json or metadata entries: old strings become {"path", "sha256"}."""
    out = []
    for e in items:
        if isinstance(e, dict):
            out.append(e)
            continue
        if not isinstance(e, str):
            raise ValueError(f"{where}: robot {e!r} is neither a path nor an entry")
        here = m.here(e) if os.path.isabs(e) else os.path.normpath(os.path.join(ROOT, e))
        entry = {"path": os.path.relpath(here, run)}
        if os.path.isfile(here):
            entry["sha256"] = sha256(here)
        out.append(entry)
    return out


def replace_strings(text, mapping, where):
    """`text` with each JSON string token of `mapping`'s keys replaced."""
    for old, new in mapping.items():
        done = False
        for ascii_ in (True, False):
            tok = json.dumps(old, ensure_ascii=ascii_)
            if tok in text:
                text = text.replace(tok, json.dumps(new, ensure_ascii=ascii_))
                done = True
        if not done:
            raise ValueError(f"{where}: cannot find the string {old!r} in the text")
    return text


def command(s, m):
    """A command line with its absolute paths relative to the repository root."""
    return " ".join(os.path.relpath(m.here(t), ROOT) if os.path.isabs(t) and m.known(t) else t
                    for t in s.split(" "))


def walk_commands(v, m, mapping):
    if isinstance(v, dict):
        for k, x in v.items():
            if k == "command" and isinstance(x, str):
                new = command(x, m)
                if new != x:
                    mapping[x] = new
            else:
                walk_commands(x, m, mapping)
    elif isinstance(v, list):
        for x in v:
            walk_commands(x, m, mapping)


def json_record(path, text, m):
    """The new text of a JSON record, or None when nothing changes."""
    d = os.path.dirname(os.path.realpath(path))
    name = os.path.basename(path)
    v = json.loads(text)
    if name == "robots.json" and isinstance(v, list):
        if all(isinstance(e, dict) for e in v):
            return None
        new = json.dumps(robot_entries(v, d, m, path), indent=2, ensure_ascii=False)
        return new + ("\n" if text.endswith("\n") else "")
    mapping = {}
    if name == "peft.json" and isinstance(v, dict) and isinstance(v.get("base"), str):
        if os.path.isabs(v["base"]):
            mapping[v["base"]] = m.rel(v["base"], d)
            pi = (v.get("spec") or {}).get("prefix_init")
            if isinstance(pi, dict) and isinstance(pi.get("dir"), str):
                old = pi["dir"]
                here = m.here(old) if os.path.isabs(old) else os.path.normpath(os.path.join(ROOT, old))
                mapping[old] = os.path.relpath(here, d)
    elif name == "adapter_config.json" and isinstance(v, dict):
        b = v.get("base_model_name_or_path")
        if isinstance(b, str) and os.path.isabs(b):
            mapping[b] = m.rel(b, d)
    elif name == "testset.json" and isinstance(v, dict):
        for p in [v.get("holdout"), v.get("train")] + [r.get("source") for r in v.get("robots", [])]:
            if isinstance(p, str) and os.path.isabs(p):
                mapping[p] = m.rel(p, d)
    elif isinstance(v, dict) and "rows" in v and ("robot" in v or "base" in v):
        # a demo's --json, captured from the repository root
        for k in ("robot", "base"):
            p = v.get(k)
            if isinstance(p, str) and os.path.isabs(p):
                mapping[p] = os.path.relpath(m.here(p), ROOT)
    walk_commands(v, m, mapping)
    if not mapping:
        return None
    new = replace_strings(text, mapping, path)
    json.loads(new)
    return new


def checkpoint_run_dir(path):
    d = os.path.dirname(os.path.realpath(path))
    if os.path.basename(d) == "checkpoints":
        return os.path.dirname(d)
    beside = os.path.join(d, "run")
    return beside if os.path.isdir(beside) else None


def safetensors_record(path, data, m):
    """The new bytes of a checkpoint, or None when nothing changes."""
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    meta = header.get("__metadata__") or {}
    run = checkpoint_run_dir(path)
    changed = False
    robots = meta.get("morphadapt.robots")
    if robots is not None:
        items = json.loads(robots)
        if any(isinstance(e, str) for e in items):
            if run is None:
                raise ValueError(f"{path}: its robots are absolute and it has no run directory "
                                 "(RUN/checkpoints/, or run/ beside it) to name them from")
            meta["morphadapt.robots"] = json.dumps(robot_entries(items, run, m, path),
                                                   separators=(",", ":"), ensure_ascii=False)
            changed = True
    base = meta.get("morphadapt.base")
    if base is not None and os.path.isabs(base) and run is not None:
        meta["morphadapt.base"] = m.rel(base, run)
        changed = True
    peft = meta.get("morphadapt.peft")
    if peft is not None and run is not None:
        spec = json.loads(peft)
        pi = spec.get("prefix_init")
        if isinstance(pi, dict) and isinstance(pi.get("dir"), str) and os.path.isabs(pi["dir"]):
            pi["dir"] = m.rel(pi["dir"], run)
            meta["morphadapt.peft"] = json.dumps(spec, separators=(",", ":"), ensure_ascii=False)
            changed = True
    if not changed:
        return None
    # the crate's layout: compact JSON, keys sorted, spaces to a multiple of 8
    h = json.dumps(header, separators=(",", ":"), sort_keys=True, ensure_ascii=False).encode()
    h += b" " * (-len(h) % 8)
    out = struct.pack("<Q", len(h)) + h + data[8 + n:]
    # the tensors are where they were: same entries, same bytes
    back = json.loads(out[8:8 + len(h)])
    strip = lambda x: {k: e for k, e in x.items() if k != "__metadata__"}
    if strip(back) != strip(json.loads(data[8:8 + n])) or out[8 + len(h):] != data[8 + n:]:
        raise ValueError(f"{path}: the rewritten header changes the tensors")
    return out


def files_of(paths, skips):
    if paths:
        out = []
        for p in paths:
            if os.path.isdir(p):
                for dp, dns, fns in os.walk(p):
                    dns.sort()
                    out += [os.path.join(dp, f) for f in sorted(fns)]
            else:
                out.append(p)
    else:
        res = subprocess.run(["git", "-C", ROOT, "ls-files", "-z"], capture_output=True)
        if res.returncode != 0:
            sys.exit("relativize_paths.py: not a git checkout: give the files or directories to rewrite")
        out = [os.path.join(ROOT, f) for f in res.stdout.decode().split("\0") if f]
    skips = [os.path.abspath(s) for s in skips]
    keep = []
    for f in out:
        a = os.path.abspath(f)
        if any(a == s or a.startswith(s + os.sep) for s in skips):
            continue
        keep.append(f)
    return keep


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("paths", nargs="*", help="files or directories (default: every tracked file)")
    ap.add_argument("--old-root", default=ROOT,
                    help="where the checkout that made the records was (default: this one's directory)")
    ap.add_argument("--skip", action="append", default=[], metavar="PATH",
                    help="leave everything under PATH as it is (repeatable)")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if anything would change")
    a = ap.parse_args()
    m = Mapper(a.old_root)
    changed, errors, live = [], [], set()
    for f in files_of(a.paths, a.skip):
        name = os.path.basename(f)
        if not (name.endswith((".json", ".safetensors")) and os.path.isfile(f)):
            continue
        run = live_run(f)
        if run:
            if run not in live:
                print(f"skipped {os.path.relpath(run)}: a live process holds its .lock", file=sys.stderr)
                live.add(run)
            continue
        try:
            if name.endswith(".safetensors"):
                data = open(f, "rb").read()
                new = safetensors_record(f, data, m)
            else:
                text = open(f, encoding="utf-8").read()
                new = json_record(f, text, m)
                new = None if new is None else new.encode("utf-8")
        except (ValueError, KeyError, json.JSONDecodeError, struct.error) as e:
            errors.append(f"{f}: {e}")
            continue
        if new is None:
            continue
        changed.append(f)
        if not a.check:
            write_atomic(f, new)
    for e in errors:
        print(f"error: {e}", file=sys.stderr)
    verb = "would rewrite" if a.check else "rewrote"
    for f in changed:
        print(f"{verb} {os.path.relpath(f)}")
    print(f"{verb} {len(changed)} files", file=sys.stderr)
    if errors or (a.check and changed):
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
