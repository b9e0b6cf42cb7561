"""The one place that sets the project's ROS 2 environment (no rclpy import here).

Every rclpy process of the project (nodes, CLI, tests, launchers) must run with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: without it, Kilted multicasts DDS discovery out of
every network interface (``ROS_LOCALHOST_ONLY`` is ignored by Kilted). ``ROS_LOG_DIR`` keeps the
per-process log files inside the project instead of ``~/.ros/log``. The Fast DDS profile shortens
discovery of late joiners (≈ 3 s → < 1 s).

Values already set by the user always win, except the two discovery variables when
``maisac launch --peers`` names peers (:func:`peers_environment`: loopback plus exactly those
hosts). Call :func:`apply_ros_environment` before ``rclpy.init()`` in-process, or pass
``env=ros_environment()`` to a subprocess.
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import re
import socket
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from maisac_ros.errors import MaisacInputError
from maisac_ros.resources import project_root, shipped_config

FASTDDS_PROFILE_NAME = 'fastdds_fast_discovery.xml'
#: The Fast DDS profile of a graph over several hosts (`ros_environment` with peers): the fast
#: discovery of FASTDDS_PROFILE_NAME plus a 50 ms writer heartbeat (default 3 s), so a datagram a
#: busy reader's socket dropped is resent within a heartbeat instead of holding up the samples
#: behind it for seconds (measured: docs/multihost.md).
FASTDDS_MULTIHOST_PROFILE_NAME = 'fastdds_multihost.xml'
PROFILE_VARIABLE = 'FASTDDS_DEFAULT_PROFILES_FILE'

#: ROS_DOMAIN_ID values handed out by :func:`domain_id_for` (0 is the ROS default: avoided).
DOMAIN_ID_MIN = 1
DOMAIN_ID_MAX = 101

#: The largest ROS_DOMAIN_ID DDS can use: Fast DDS's ports are 7400 + 250 * id + offsets (up to
#: 11 + 2 per participant), and a UDP port is below 65536 (docs.ros.org, Concepts, "About Domain
#: ID"). At 233 Fast DDS logs "Calculated port number is too high" and every participant fails.
DOMAIN_ID_LIMIT = 232


def fastdds_profile_path() -> Path | None:
    """Path of the project's Fast DDS profile (checkout or installed share), or None."""
    return shipped_config(FASTDDS_PROFILE_NAME)


def ros_defaults() -> dict[str, str]:
    """The project's default ROS environment variables."""
    defaults = {
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'ROS_LOG_DIR': str(project_root() / '.ros' / 'log'),
    }
    profile = fastdds_profile_path()
    if profile is not None:
        defaults[PROFILE_VARIABLE] = str(profile)
    return defaults


def ros_environment(env: Mapping[str, str] | None = None, peers: Sequence[str] = ()) -> dict[str, str]:
    """Return a copy of ``env`` (default ``os.environ``) with the project's ROS defaults added.

    Values already present in ``env`` are kept (user overrides win); with ``peers`` (checked
    addresses, `parse_static_peers`) the discovery variables are `peers_environment`'s, whatever
    ``env`` says (the user asked for exactly those hosts), and the Fast DDS profile is the
    multi-host one unless ``env`` names a profile of the user's own.
    """
    out = dict(os.environ if env is None else env)
    defaults = ros_defaults()
    own_profile = out.get(PROFILE_VARIABLE) not in (None, defaults.get(PROFILE_VARIABLE))
    for key, value in defaults.items():
        out.setdefault(key, value)
    if peers:
        out.update(peers_environment(peers))
        profile = shipped_config(FASTDDS_MULTIHOST_PROFILE_NAME)
        if profile is not None and not own_profile:
            out[PROFILE_VARIABLE] = str(profile)
    return out


def peers_environment(peers: Sequence[str]) -> dict[str, str]:
    """The discovery variables of a graph split over hosts: loopback plus exactly ``peers``.

    ``LOCALHOST`` with ``ROS_STATIC_PEERS`` (rmw_fastrtps, Kilted): the participant listens on no
    multicast locator and announces itself by unicast to 127.0.0.1 and to each peer (every
    participant port of the domain, 32 per host), never to the multicast group; ``SUBNET`` would add
    the multicast group 239.255.0.1 to those announcements, and ``OFF`` ignores the peers and
    discovers nothing at all. Measured in tests/ros/test_multihost.py; docs/multihost.md.
    """
    return {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_STATIC_PEERS': ';'.join(peers)}


#: A host name as RFC 1123 spells one: dot-separated labels of letters, digits and inner hyphens.
_HOST_LABEL = re.compile(r'(?!-)[A-Za-z0-9-]{1,63}(?<!-)')
#: rmw's limit on one ROS_STATIC_PEERS entry (RMW_DISCOVERY_OPTIONS_STATIC_PEERS_MAX_LENGTH - 1).
PEER_MAX_LENGTH = 255


def parse_static_peers(text: str, field: str = '--peers') -> list[str]:
    """``ADDR,ADDR,...`` -> the peers, each an IPv4 address of a host or a host name that resolves
    to one (as rmw_fastrtps takes them: the first IPv4 address of the name).

    Refused, with MaisacInputError naming ``field``: an empty list or entry, the same peer twice,
    an entry that is neither (``10.0.0.300``, ``a;b``), an IPv6 address (rmw_fastrtps resolves
    peers to IPv4 only), an address that is no single host (``0.0.0.0``, multicast, broadcast:
    discovery would leave for every host they reach), a name that does not resolve (a node would
    fail to start). A name is looked up here, once, as each node would look it up.
    """
    allowed = 'a comma-separated list of IPv4 addresses or host names of the other hosts'
    peers = [p.strip() for p in str(text).split(',')]
    if not any(peers):
        raise MaisacInputError(field, allowed, text)
    seen: set[str] = set()
    for peer in peers:
        if not peer:
            raise MaisacInputError(field, allowed + ' (an empty entry)', text)
        if peer in seen:
            raise MaisacInputError(field, 'each peer once', peer)
        seen.add(peer)
        if re.fullmatch(r'[0-9.]+', peer):  # looks like a dotted quad: must be one, no DNS lookup
            try:
                address = ipaddress.IPv4Address(peer)
            except ValueError:
                raise MaisacInputError(field, 'IPv4 addresses a.b.c.d with each part in 0..255', peer) from None
            _check_single_host(address, field)
            continue
        if ':' in peer:
            try:
                ipaddress.IPv6Address(peer)
            except ValueError:
                pass
            else:
                raise MaisacInputError(field, 'IPv4 addresses (rmw_fastrtps resolves peers to IPv4 only)', peer)
        labels = peer.rstrip('.').split('.')
        if len(peer) > PEER_MAX_LENGTH or not all(_HOST_LABEL.fullmatch(label) for label in labels):
            raise MaisacInputError(field, 'IPv4 addresses or host names (letters, digits, hyphens, dots)', peer)
        try:
            resolved = socket.getaddrinfo(peer, None, socket.AF_INET)
        except (socket.gaierror, UnicodeError) as exc:
            raise MaisacInputError(field, 'host names that resolve to an IPv4 address', f'{peer}: {exc}') from None
        _check_single_host(ipaddress.IPv4Address(resolved[0][4][0]), field, peer)
    return peers


def _check_single_host(address: ipaddress.IPv4Address, field: str, name: str | None = None) -> None:
    if address.is_unspecified or address.is_multicast or address == ipaddress.IPv4Address('255.255.255.255'):
        kind = 'unspecified' if address.is_unspecified else 'multicast' if address.is_multicast else 'broadcast'
        shown = str(address) if name is None else f'{name} = {address}'
        raise MaisacInputError(field, f'the address of one host, not {kind}', shown)


def apply_ros_environment() -> dict[str, str]:
    """Set the project's ROS defaults on ``os.environ`` (setdefault) and create the log dir.

    Must run before ``rclpy.init()``. Returns the variables now in force.
    """
    for key, value in ros_defaults().items():
        os.environ.setdefault(key, value)
    Path(os.environ['ROS_LOG_DIR']).mkdir(parents=True, exist_ok=True)
    return {key: os.environ[key] for key in ros_defaults()}


#: Scheduling policy of node processes: ``batch`` (default) or ``other`` (Linux's normal policy).
SCHED_POLICY_ENV = 'MAISAC_SCHED_POLICY'


def prepare_node_process() -> dict[str, str]:
    """Entry of every node process: :func:`apply_ros_environment`, then the scheduling policy.

    Node processes run ``SCHED_BATCH`` unless ``MAISAC_SCHED_POLICY=other``: every DDS write wakes
    the reader's threads, and under the normal policy a woken reader preempts the writer in the
    middle of its burst of per-pulse messages, so each message costs two context switches. A batch
    thread is not preempted by wake-ups and the readers take the burst in one go (the gain is in
    docs/ros.md, Performance). Any process may select it (no privilege). Set here before rclpy
    starts its threads (they inherit it), and on the threads already running (numpy's BLAS pool).
    """
    env = apply_ros_environment()
    policy = os.environ.get(SCHED_POLICY_ENV, 'batch')
    if policy not in ('batch', 'other'):
        print(
            f'{SCHED_POLICY_ENV}: must be batch or other, got {policy!r}; keeping the default policy', file=sys.stderr
        )
    elif policy == 'batch' and hasattr(os, 'SCHED_BATCH'):
        try:
            threads = [int(t) for t in os.listdir('/proc/self/task')]
        except OSError:
            threads = [0]
        for tid in threads:
            with contextlib.suppress(OSError):  # e.g. a sandbox without the syscall: run as is
                os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0))
    return env


def check_domain_id(env: Mapping[str, str] | None = None) -> int:
    """The ROS_DOMAIN_ID of ``env`` (default ``os.environ``) as DDS will use it; unset or empty = 0.

    MaisacInputError (one line: every command that starts rclpy processes checks it before the
    first one starts) unless it is a decimal integer in 0..DOMAIN_ID_LIMIT: rcl reads it with
    ``strtoul(text, NULL, 0)``, so ``-1`` silently becomes the default domain 0, ``010`` is
    octal 8 and ``12abc`` is 12, and above 232 every participant fails in Fast DDS (~190 lines
    from a launch).
    """
    text = (os.environ if env is None else env).get('ROS_DOMAIN_ID', '')
    if text == '':
        return 0
    if not re.fullmatch(r'0|[1-9][0-9]{0,5}', text) or int(text) > DOMAIN_ID_LIMIT:
        raise MaisacInputError(
            'ROS_DOMAIN_ID',
            f'a decimal integer in 0..{DOMAIN_ID_LIMIT} (DDS derives its UDP ports from it: 7400 + 250 * id + '
            'offsets must stay below 65536), or unset for 0',
            text,
        )
    return int(text)


def domain_id_for(token: int) -> int:
    """Map an integer (e.g. a pid) to a ROS_DOMAIN_ID in ``DOMAIN_ID_MIN..DOMAIN_ID_MAX``."""
    span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
    return DOMAIN_ID_MIN + int(token) % span
