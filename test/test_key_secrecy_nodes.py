"""The secret key never leaves reference_node: logs, topics, diagnostics, parameters.

Starts the real node as a process on its own ROS domain (localhost only) with a key file,
subscribes to every topic it publishes, reads every parameter it declares and searches all of
it, and the process's console and log files, for the key (hex, upper-case hex, raw bytes) and
for the values derived from it (initial conditions before and after burn-in, as text and as
the float64 bytes a message would carry).
"""

import importlib
import os
import signal
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from chaos_patrol import keys
from chaos_patrol.reference import ReferenceConfig, SecureReference, calibrate

KEY = bytes((7 * i + 3) % 256 for i in range(32))


def _needles(key: bytes) -> tuple[list[bytes], list[str]]:
    """Byte strings and text that must not appear anywhere."""
    cfg = ReferenceConfig()
    gen = SecureReference(cfg, key)
    values = []
    for idx, name in enumerate(cfg.systems):
        from chaos_patrol.chaos import get_system
        system = get_system(name)
        cal = calibrate(name)
        x0, _ = keys.derive_initial_state(key, f'ic/{idx}/{name}', np.array(system.x0),
                                          cal.low, cal.high, cfg.key_ic_spread)
        values += list(x0)
    for stepper in gen._steppers:
        values += list(stepper.x)
    raw = [key, key.hex().encode(), key.hex().upper().encode()]
    raw += [struct.pack('<d', v) for v in values] + [struct.pack('>d', v) for v in values]
    text = [key.hex(), key.hex().upper(), key.hex()[:12]]
    for v in values:
        text += [repr(float(v)), f'{v:.6f}', f'{v:.5g}'.rstrip('0')]
    return raw, [t for t in text if len(t) >= 6]


def _message_class(type_name: str):
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


@pytest.fixture
def own_domain():
    domain = 101 + os.getpid() % 100
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return domain, env


def test_key_never_appears_in_node_outputs(tmp_path, own_domain):
    import rclpy
    from rcl_interfaces.srv import GetParameters, ListParameters
    from rclpy.serialization import serialize_message

    domain, env = own_domain
    keyfile = tmp_path / 'key'
    keyfile.write_text(KEY.hex() + '\n')
    os.chmod(keyfile, 0o600)
    env['ROS_LOG_DIR'] = str(tmp_path / 'log')
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'chaos_patrol.nodes.reference_node', '--ros-args',
         '-p', f'key_file:={keyfile}', '--log-level', 'reference_node:=debug'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('secrecy_probe', context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received: dict[str, list] = {}
    subscribed = set()
    params_text = ''
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
            for name, types in node.get_topic_names_and_types():
                if name in subscribed:
                    continue
                publishers = node.get_publishers_info_by_topic(name)
                if not any(p.node_name == 'reference_node' for p in publishers):
                    continue
                subscribed.add(name)
                received[name] = []
                node.create_subscription(_message_class(types[0]), name,
                                         lambda m, n=name: received[n].append(m), 50,
                                         raw=False)
            # /rosout and /parameter_events carry messages only now and then; the console
            # and the log files hold every log line anyway.
            steady = [t for t in subscribed if t not in ('/rosout', '/parameter_events')]
            if len(steady) >= 4 and all(len(received[t]) >= 2 for t in steady):
                break
        assert proc.poll() is None, proc.communicate()[1].decode(errors='replace')
        assert {'/reference/path', '/reference/point', '/reference/mode',
                '/diagnostics'} <= subscribed
        # every declared parameter, read back through the node's own services
        lister = node.create_client(ListParameters, '/reference_node/list_parameters')
        getter = node.create_client(GetParameters, '/reference_node/get_parameters')
        assert lister.wait_for_service(timeout_sec=10.0)
        fut = lister.call_async(ListParameters.Request(depth=0))
        executor.spin_until_future_complete(fut, timeout_sec=10.0)
        names = list(fut.result().result.names)
        assert 'key_file' in names and len(names) > 20
        fut = getter.call_async(GetParameters.Request(names=names))
        executor.spin_until_future_complete(fut, timeout_sec=10.0)
        params_text = '\n'.join(f'{n}={v}' for n, v in zip(names, fut.result().values))
        for _ in range(20):                         # a little more traffic after the probes
            executor.spin_once(timeout_sec=0.1)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=15.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        node.destroy_node()
        context.try_shutdown()

    raw_needles, text_needles = _needles(KEY)
    blobs = [out, err, params_text.encode()]
    texts = [out.decode(errors='replace'), err.decode(errors='replace'), params_text]
    for root, _, files in os.walk(tmp_path / 'log'):
        for f in files:
            data = (tmp_path / 'log' / root / f).read_bytes()
            blobs.append(data)
            texts.append(data.decode(errors='replace'))
    n_messages = 0
    for name, msgs in received.items():
        for m in msgs:
            blobs.append(serialize_message(m))
            texts.append(str(m))
            n_messages += 1
    assert n_messages > 20
    assert 'reference generator ready' in texts[0] + texts[1] + ''.join(texts[3:])
    leaked_raw = [n.hex()[:16] for n in raw_needles if any(n in b for b in blobs)]
    leaked_text = [t for t in text_needles if any(t in x for x in texts)]
    assert not leaked_raw and not leaked_text
