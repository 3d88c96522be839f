"""``python -m geopid.mavlink.signing keygen PATH [--passphrase TEXT | --passphrase-file FILE]``: write a signing key file.

Without a passphrase the key is random (``secrets``). With one it is
``SHA-256(passphrase)``, what MAVProxy's ``signing setup PASSPHRASE`` and
QGroundControl use, so those accept the same link. The file is the hex format of
:mod:`geopid.mavlink.signing.keys`, mode 0600; an existing file is never overwritten.
``python -m geopid.mavlink.signing check PATH`` validates a file and prints its fingerprint.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from geopid.mavlink.signing.keys import KeyFileError, key_from_passphrase, load_key, random_key, write_key


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m geopid.mavlink.signing", description="MAVLink 2 signing key files")
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("keygen", help="write a new key file (mode 0600)")
    g.add_argument("path")
    src = g.add_mutually_exclusive_group()
    src.add_argument("--passphrase", help="derive the key as SHA-256(passphrase) (MAVProxy/QGC convention)")
    src.add_argument("--passphrase-file", help="read the passphrase from this file (first line)")
    c = sub.add_parser("check", help="validate a key file")
    c.add_argument("path")
    ns = p.parse_args(argv)
    if ns.cmd == "check":
        try:
            key = load_key(ns.path)
        except KeyFileError as exc:
            print(f"geopid.mavlink.signing: {exc}", file=sys.stderr)
            return 2
        for w in key.warnings:
            print(f"geopid.mavlink.signing: warning: {w}", file=sys.stderr)
        print(f"{ns.path}: valid MAVLink signing key, fingerprint {key.fingerprint}")
        return 0
    if ns.passphrase_file:
        try:
            with open(ns.passphrase_file, encoding="utf-8") as f:
                phrase = f.readline().rstrip("\r\n")
        except OSError as exc:
            print(f"geopid.mavlink.signing: {ns.passphrase_file}: {exc.strerror}", file=sys.stderr)
            return 2
        key, how = key_from_passphrase(phrase), "SHA-256 of a passphrase"
    elif ns.passphrase is not None:
        key, how = key_from_passphrase(ns.passphrase), "SHA-256 of a passphrase"
    else:
        key, how = random_key(), "random"
    try:
        write_key(ns.path, key, f"MAVLink 2 signing key ({how}); keep it secret")
    except FileExistsError:
        print(f"geopid.mavlink.signing: {ns.path}: exists; not overwritten", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"geopid.mavlink.signing: {ns.path}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"wrote {ns.path} (fingerprint {key.fingerprint})")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
