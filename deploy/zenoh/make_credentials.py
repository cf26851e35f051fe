"""Generate real credentials for a secure deployment (never commit the output).

Writes, with owner-only permissions, into ``out/zenoh/`` by default (git-ignored, outside the
image's build inputs):

- ``credentials.txt``: the router's ``user:password`` dictionary (``transport/auth/usrpwd``);
- ``<user>.json5``: each user's client configuration with its password filled in
  (``--tls`` for the TLS variant); give each host only the files of the users it runs.

Usage::

    python -m deploy.zenoh.make_credentials [--out DIR] [--tls] [--force]
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
from pathlib import Path

from deploy.zenoh import policy

DEFAULT_OUT = Path("out/zenoh")
PASSWORD_BYTES = 24


def read_dictionary(path: Path) -> dict[str, str]:
    """``user:password`` lines (the router's format) as a dict."""
    users = {}
    for line in path.read_text().splitlines():
        if line.strip():
            user, _, password = line.partition(":")
            users[user] = password
    return users


def make(out: Path, tls: bool = False, force: bool = False) -> dict[str, str]:
    """Write the dictionary and client configurations; return the passwords by user.

    Existing passwords are kept (so a re-run after adding a user does not lock every host out)
    unless ``force`` is set.
    """
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    dictionary = out / "credentials.txt"
    old = read_dictionary(dictionary) if dictionary.exists() and not force else {}
    passwords = {
        user: old.get(user) or secrets.token_urlsafe(PASSWORD_BYTES) for user in policy.USERS
    }
    _write_private(dictionary, "".join(f"{u}:{p}\n" for u, p in passwords.items()))
    tls_dir = policy.TLS_DIR if tls else None
    for user, password in passwords.items():
        conf = policy.client_config(user, password, tls_dir=tls_dir)
        text = policy.render(
            conf,
            f"zenoh client for {user!r}: SECRET, do not commit.",
            "deploy.zenoh.make_credentials",
        )
        _write_private(out / f"{user}.json5", text)
    return passwords


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)  # also when the file existed with wider permissions


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"Output directory (default {DEFAULT_OUT})."
    )
    parser.add_argument(
        "--tls", action="store_true", help="Client configurations for the TLS variant."
    )
    parser.add_argument("--force", action="store_true", help="New passwords for every user.")
    args = parser.parse_args(argv)
    passwords = make(args.out, tls=args.tls, force=args.force)
    print(json.dumps({"written": str(args.out), "users": sorted(passwords)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
