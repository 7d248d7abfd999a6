"""``chaos_patrol_keygen KEYFILE [--link] [--eeprom IMAGE.hex] [--force]``: make a key file.

The key is 256 bits from the operating system's random source, written as 64 hex digits to a
file created with mode 0600 from the start. Nothing of the key is printed.

* ``chaos_patrol_keygen path.key``: the path key of ``reference_node`` (``key_file``).
* ``chaos_patrol_keygen --link robot1.link.key --eeprom robot1.eeprom.hex``: a robot's link
  key (``serial_bridge_node`` / ``robot_emulator`` ``link_key_file``), separate from the path
  key, and the Intel-HEX EEPROM image that gives the firmware the same key (docs/protocol.md
  section 5). With ``--eeprom`` and an existing KEYFILE the image is made from that key. The
  image is refused inside a git work tree: it must never land in a repository.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from chaos_patrol import keys


def _inside_git_tree(path: Path) -> Path | None:
    for parent in path.resolve().parents:
        if (parent / '.git').exists():
            return parent
    return None


def main(args: list[str] | None = None) -> int:
    """Entry point; returns 0 on success, 1 if a file exists or cannot be written."""
    parser = argparse.ArgumentParser(
        prog='chaos_patrol_keygen',
        description='Create a fresh 256-bit secret key file (hex, mode 0600): the path key of '
                    'reference_node, or with --link a robot\'s link key (and with --eeprom the '
                    'EEPROM image for its firmware). The key itself is never printed.')
    parser.add_argument('keyfile', help='path of the key file to create')
    parser.add_argument('--link', action='store_true',
                        help='a link key for serial_bridge_node / the robot firmware')
    parser.add_argument('--eeprom', metavar='IMAGE.hex',
                        help='also write the Intel-HEX EEPROM image of the link key (mode '
                             '0600, outside any git work tree) for avrdude')
    parser.add_argument('--force', action='store_true',
                        help='replace existing files (an old key is lost)')
    ns = parser.parse_args(args)
    if ns.eeprom and not ns.link:
        parser.error('--eeprom needs --link (the firmware holds the link key, not the path key)')
    keyfile = Path(ns.keyfile)
    try:
        if ns.eeprom:
            from chaos_patrol.link.eeprom import write_eeprom_image
            repo = _inside_git_tree(Path(ns.eeprom))
            if repo is not None:
                print(f'chaos_patrol_keygen: {ns.eeprom} is inside the git work tree {repo}: '
                      'write the image elsewhere (it holds the secret key)', file=sys.stderr)
                return 1
        made = not (ns.eeprom and keyfile.exists() and not ns.force)
        if made:
            keys.write_new_key(keyfile, overwrite=ns.force)
        if ns.eeprom:
            write_eeprom_image(ns.eeprom, keys.load_key(keyfile), overwrite=ns.force)
    except keys.KeyFileError as exc:
        print(f'chaos_patrol_keygen: {exc}', file=sys.stderr)
        return 1
    except FileExistsError:
        print(f'chaos_patrol_keygen: {ns.eeprom}: already exists (use --force to replace it)',
              file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'chaos_patrol_keygen: cannot write ({exc.strerror}: {exc.filename})',
              file=sys.stderr)
        return 1
    if not ns.link:
        print(f'wrote a new 256-bit key to {keyfile} (mode 0600); set reference_node '
              'key_file to it')
        return 0
    if made:
        print(f'wrote a new 256-bit link key to {keyfile} (mode 0600); set '
              'serial_bridge_node link_key_file to it')
    if ns.eeprom:
        print(f'wrote the EEPROM image of {keyfile} to {ns.eeprom} (mode 0600); flash it with '
              f'"avrdude -p m2560 -c wiring -P PORT -U eeprom:w:{ns.eeprom}:i", then delete it')
    return 0


if __name__ == '__main__':
    sys.exit(main())
