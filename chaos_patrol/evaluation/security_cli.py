"""``chaos_patrol_security_eval``: coverage and unpredictability of the secure path.

Examples::

    chaos_patrol_security_eval --out report/security            # the issue-5 scenario
    chaos_patrol_security_eval --quick --out /tmp/sec           # a smoke run in ~1 minute
    chaos_patrol_security_eval --set area_width_m=20.0 --set observer.noise_m=0.3
    chaos_patrol_security_eval --set map_file=config/maps/office.yaml --set observer_skill=false \
        --set 'paths=[chaotic,random_waypoints]'  # sim.yaml + sim_office.yaml's design
    chaos_patrol_security_eval --params my_sim.yaml --params my_overlay.yaml \
        --set observer_skill=false --set 'paths=[chaotic]'   # another design, its map
    chaos_patrol_security_eval --config eval.yaml --key-file ~/.chaos_patrol/key

Writes ``security.json``, ``security.md`` and (unless ``--no-plots``) ``capture.png``,
``coverage.png`` and ``skill.png`` into ``--out``; progress goes to stderr. A key file, if
given, replaces evaluation key 0; the outputs hold path statistics only, never the key or
values derived from it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from chaos_patrol import keys
from chaos_patrol.config import ConfigError, load_yaml
from chaos_patrol.evaluation import security as sec

#: Settings of ``--quick``: a short run with few keys (figures are indicative only).
QUICK: dict[str, Any] = {'n_keys': 4, 'n_model_keys': 3, 'duration_s': 600.0,
                         'sample_period_s': 0.1}


def _set(mapping: dict[str, Any], assignment: str) -> None:
    """Apply one ``dotted.key=value`` (value parsed as YAML) to a nested mapping."""
    if '=' not in assignment:
        raise ConfigError(f'--set {assignment!r}: expected KEY=VALUE')
    name, text = assignment.split('=', 1)
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise ConfigError(f'--set {name}: cannot parse the value {text!r}') from None
    parts = name.strip().split('.')
    node = mapping
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f'--set {name}: {part} is not a section')
        node = child
    node[parts[-1]] = value


def build_config(config_file: str | None, assignments: list[str], quick: bool,
                 params: list[str] | None = None) -> sec.SecurityConfig:
    """Merge ``--quick``, the config file, ``--params`` and ``--set`` (in that order) and
    validate."""
    mapping: dict[str, Any] = dict(QUICK) if quick else {}
    if config_file:
        data = load_yaml(config_file)
        data = data.get('security', data) if isinstance(data, dict) else data
        if not isinstance(data, dict):
            raise ConfigError(f'{config_file}: expected a "security" mapping')
        for k, v in data.items():
            if isinstance(v, dict) and isinstance(mapping.get(k), dict):
                mapping[k] = {**mapping[k], **v}
            else:
                mapping[k] = v
    if params:
        mapping['params'] = list(params)
    for a in assignments:
        _set(mapping, a)
    return sec.load_config(mapping)


def plot(result: dict[str, Any], out: Path) -> list[Path]:
    """Write coverage-over-time, capture and skill-versus-horizon plots; return their paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    written = []
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for name, r in result['paths'].items():
        c = r['coverage']
        ax.plot([x / 60.0 for x in c['curve_t_s']], [100 * y for y in c['curve_mean']],
                label=name)
    target = result['config']['coverage_target']
    ax.axhline(100 * target, color='k', lw=0.8, ls='--')
    ax.set_xlabel('time [min]')
    ax.set_ylabel('cells visited [%]')
    ax.set_title('coverage (mean over keys/seeds)')
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / 'coverage.png'
    fig.savefig(path, dpi=120)
    plt.close(fig)
    written.append(path)

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    names = list(result['paths'])
    durations = list(next(iter(result['paths'].values()))['capture'])
    width = 0.8 / max(len(durations), 1)
    for j, d in enumerate(durations):
        best = [result['paths'][n]['capture'][d]['best'] for n in names]
        mean = np.array([b['mean'] for b in best])
        err = np.abs(np.array([b['ci95'] for b in best]).T - mean)
        ax.bar(np.arange(len(names)) + (j - (len(durations) - 1) / 2) * width, mean, width,
               yerr=err, capsize=3, label=f'D = {d} s')
    ax.set_xticks(np.arange(len(names)), names, rotation=20, fontsize=8)
    ax.set_ylabel('capture probability')
    ax.set_ylim(0.0, 1.0)
    ax.set_title('weakest target, best intruder (95 % intervals over keys)')
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / 'capture.png'
    fig.savefig(path, dpi=120)
    plt.close(fig)
    written.append(path)

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for name, r in result['paths'].items():
        hs = sorted(r['best_skill'], key=float)
        ax.plot([float(h) for h in hs], [r['best_skill'][h] for h in hs], marker='o',
                label=name)
    ax.axhline(0.0, color='k', lw=0.8)
    ax.set_xlabel('prediction horizon [s]')
    ax.set_ylabel('skill of the best observer')
    ax.set_title('predictability (lower is more secure)')
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / 'skill.png'
    fig.savefig(path, dpi=120)
    plt.close(fig)
    written.append(path)
    return written


def main(args: list[str] | None = None) -> int:
    """Entry point; 0 on success, 1 if a target is missed with ``--check``, 2 on bad input."""
    parser = argparse.ArgumentParser(
        prog='chaos_patrol_security_eval',
        description='Weakest-target capture probability against intruders, coverage, '
                    'idleness, entropy and observer skill of the secure chaotic path and of '
                    'baseline patrols; key sensitivity to one flipped bit.')
    parser.add_argument('--config', help='YAML file with a "security" section')
    parser.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                        help='override one setting, e.g. n_keys=30, observer.noise_m=0.2, '
                             'reference.waypoint.max_distance_m=8.0 (repeatable)')
    parser.add_argument('--params', action='append', default=[], metavar='FILE',
                        help='ROS parameter file whose reference_node section is the chaotic '
                             'design (repeatable, later files win, as in scripts/dev.sh demo); '
                             'default: config/sim.yaml and, on a shipped map, its overlay '
                             'config/sim_<map>.yaml')
    parser.add_argument('--quick', action='store_true',
                        help=f'short smoke run: {QUICK} (figures indicative only)')
    parser.add_argument('--out', default='report/security', help='output directory')
    parser.add_argument('--key-file', help='evaluate this key as key 0 (never written out)')
    parser.add_argument('--allow-insecure-key-permissions', action='store_true',
                        help='accept a key file readable by group or others')
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG plots')
    parser.add_argument('--check', action='store_true',
                        help='exit with status 1 if a target is missed')
    ns = parser.parse_args(args)
    try:
        cfg = build_config(ns.config, ns.set, ns.quick, ns.params)
    except ConfigError as exc:
        print(f'chaos_patrol_security_eval: {exc}', file=sys.stderr)
        return 2
    key = None
    if ns.key_file:
        try:
            key = keys.load_key(ns.key_file, ns.allow_insecure_key_permissions)
        except keys.KeyFileError as exc:
            print(f'chaos_patrol_security_eval: {exc}', file=sys.stderr)
            return 2
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    result = sec.run(cfg, sec.stderr_progress(), key)
    del key
    sys.stderr.write('\n')
    (out / 'security.json').write_text(json.dumps(result, indent=1) + '\n')
    table = sec.markdown(result)
    (out / 'security.md').write_text(table)
    if not ns.no_plots:
        plot(result, out)
    print(table)
    print(f'written to {out}/')
    if ns.check and not result.get('targets', {}).get('all_met', True):
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
