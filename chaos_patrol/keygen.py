"""``chaos_patrol_keygen KEYFILE [--force]``: create a fresh 256-bit key file, mode 0600.

The key is drawn from the operating system's random source and written as 64 hex digits; the
file is created with mode 0600 from the start. Nothing of the key is printed.
"""

from __future__ import annotations

import argparse
import sys

from chaos_patrol import keys


def main(args: list[str] | None = None) -> int:
    """Entry point; returns 0 on success, 1 if the file exists or cannot be written."""
    parser = argparse.ArgumentParser(
        prog='chaos_patrol_keygen',
        description='Create a fresh 256-bit secret key file (hex, mode 0600) for '
                    'reference_node. The key itself is never printed.')
    parser.add_argument('keyfile', help='path of the key file to create')
    parser.add_argument('--force', action='store_true',
                        help='replace an existing file (its old key is lost)')
    ns = parser.parse_args(args)
    try:
        path = keys.write_new_key(ns.keyfile, overwrite=ns.force)
    except keys.KeyFileError as exc:
        print(f'chaos_patrol_keygen: {exc}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'chaos_patrol_keygen: key file {ns.keyfile}: cannot write ({exc.strerror})',
              file=sys.stderr)
        return 1
    print(f'wrote a new 256-bit key to {path} (mode 0600); set reference_node key_file to it')
    return 0


if __name__ == '__main__':
    sys.exit(main())
