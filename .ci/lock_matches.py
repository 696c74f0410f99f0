"""Exit 1 unless the installed distributions are exactly those pinned in a lock file.

`pip install -r LOCK -e .` could still resolve something beside the lock (a requirement the lock
missed); this says which, so a drifting install fails CI instead of passing on other versions.
"""

import re
import sys
from importlib import metadata

BOOTSTRAP = {"pip", "setuptools", "wheel", "swingjax"}


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def main(lock_path: str) -> int:
    pinned = {}
    for line in open(lock_path, encoding="utf-8"):
        m = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?==([^\s;#]+)", line)
        if m:
            pinned[canonical(m.group(1))] = m.group(3)
    installed = {canonical(d.metadata["Name"]): d.version for d in metadata.distributions()}
    wrong = [f"{n} {v} (lock: {pinned[n]})" for n, v in sorted(installed.items())
             if n in pinned and pinned[n] != v]
    extra = [f"{n} {v}" for n, v in sorted(installed.items()) if n not in pinned and n not in BOOTSTRAP]
    missing = [n for n in sorted(pinned) if n not in installed]
    for what, items in (("other version than locked", wrong), ("not in the lock", extra), ("missing", missing)):
        if items:
            print(f"{lock_path}: {what}: {', '.join(items)}", file=sys.stderr)
    if wrong or extra or missing:
        return 1
    print(f"{lock_path}: {len(pinned)} locked distributions installed, nothing else")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
