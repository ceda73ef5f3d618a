"""Carry unfinished campaign runs to the next machine: their checkpoints into git, and back into runs/.

Background runs end with the session, and the next session may start on a fresh machine without runs/. ``save``
copies every checkpoint under runs/ (``*.ckpt.h5``) and what a run resumes from (each compressed shear sample
``X.h5`` without its ``X.sheared.h5``; each ensemble directory's ``manifest.json``) into
``campaign_state/`` (replacing what was there) and, with ``--commit``, commits that directory alone (``git add -f``:
``*.h5`` is ignored). ``restore`` copies the files back into runs/ where they are absent, so that the campaign
commands resume each run from its checkpoint, bit for bit. Finished samples are not stashed: their records are in
docs/ already, and the campaigns skip them.

    python benchmarks/campaign_stash.py save [--commit]     # before the session ends
    python benchmarks/campaign_stash.py restore             # at the start of the next one, before the campaigns
"""

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

RUNS = Path("runs")
STASH = Path("campaign_state")


def unfinished() -> list[Path]:
    """Every checkpoint under runs/, every compressed shear sample whose shear has not finished (its checkpoint
    continues it), and their ensembles' manifests."""
    keep = set(RUNS.rglob("*.ckpt.h5"))
    keep |= {f for f in RUNS.glob("shear/*/*/sample_???.h5") if not f.with_suffix(".sheared.h5").exists()}
    for ckpt in sorted(keep):
        for parent in ckpt.parents:
            if (parent / "manifest.json").exists():
                keep.add(parent / "manifest.json")
                break
    return sorted(p for p in keep if p.exists())


def save(commit: bool) -> None:
    files = unfinished()
    if STASH.exists():
        shutil.rmtree(STASH)
    for path in files:
        target = STASH / path.relative_to(RUNS)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)
    size = sum(p.stat().st_size for p in files)
    print(f"stashed {len(files)} files ({size / 1e6:.1f} MB) into {STASH}/")
    if commit:
        subprocess.run(["git", "add", "-A", "-f", str(STASH)], check=True)
        subprocess.run(["git", "commit", "-q", "--only", str(STASH), "-m",
                        f"campaign_state: checkpoints of {sum(p.name.endswith('.ckpt.h5') for p in files)} unfinished "
                        "runs, for the next machine (benchmarks/campaign_stash.py restore)"])


def restore() -> None:
    restored = 0
    for path in sorted(STASH.rglob("*")):
        target = RUNS / path.relative_to(STASH)
        if path.is_file() and not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, target)
            restored += 1
    print(f"restored {restored} files into {RUNS}/")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    sub.add_parser("save").add_argument("--commit", action="store_true")
    sub.add_parser("restore")
    a = ap.parse_args(argv)
    save(a.commit) if a.what == "save" else restore()
    return 0


if __name__ == "__main__":
    sys.exit(main())
