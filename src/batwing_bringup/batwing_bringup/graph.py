"""The main job's graph without ROS: where things are installed, the job's configuration, the
child processes and their supervision, the job's domain, its verdicts and its summary.

batwing-run (:mod:`batwing_bringup.main_job`) wires these to its rclpy node; the launch file
reads the same :class:`JobConfig` and :func:`find_params_file`. Everything here is plain Python
with plain tests (src/batwing_bringup/test/test_bringup_graph.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import errno
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, Mapping, MutableMapping, Sequence

import yaml

from batwing_common import lifeline, topics
from batwing_common.link_state import LinkState
from batwing_common.params_file import node_parameters, section_key

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
#: RigStatus.link_state names and the UP value (batwing_common.link_state, their one home)
LINK_NAMES = {s.value: s.name for s in LinkState}
LINK_UP = LinkState.UP
DIAG_ERROR = 2      # diagnostic_msgs/DiagnosticStatus.ERROR

#: The namespace of every batwing node, for both the launch file and batwing-run (``-r
#: __ns:=/batwing``, NAMESPACE_ARGS); its home, with every topic's relative name, is
#: batwing_common.topics. The nodes name their topics and services relatively
#: (``motor_currents``, ``sim/joint_states``, ``stop``), so the full names are
#: /batwing/motor_currents, /batwing/sim/joint_states, /batwing/stop, ...; /diagnostics, /tf,
#: /tf_static, /clock (absolute in the nodes), /rosout and /parameter_events stay global.
#: Another name for one topic is a remap (``-r motor_currents:=/elsewhere``), not a parameter.
NAMESPACE, NAMESPACE_ARGS = topics.NAMESPACE, topics.NAMESPACE_ARGS

# Node names of a batwing graph (the job's, the launch file's, the player's): another graph on
# the job's domain is one where any of these already runs.
BATWING_NODE_NAMES = frozenset({'batwing_run', 'recorder_node', 'driver_node', 'sim_node',
                                'analysis_node', 'flap_profile', 'player_node',
                                'foxglove_node', 'wing_tf_node'})
DOMAIN_ID_MAX = 101       # defaults stay in 0-101 (above, Fast DDS's ports may meet the
DOMAIN_ID_LIMIT = 232     # ephemeral ones on Linux); 232: the highest its port scheme allows


#: Nodes whose sample-paced thread --realtime puts at SCHED_FIFO (batwing_common.realtime), and
#: their priority relative to --realtime's: the rig's link above the twin, so that a twin that
#: cannot keep up (it then takes a whole core) never delays the driver's reader
REALTIME_NODES = {'driver_node': 0, 'sim_node': -10}
REALTIME_PRIORITY = 40     # below the IRQ threads (50) of a PREEMPT_RT kernel
#: Under --realtime the recorder runs, whole process, at this SCHED_FIFO priority: below every
#: paced thread, above the machine's normal load, so that it keeps up (at normal priority under
#: real-time threads and a loaded machine it lost half the 1 kHz samples: bench/graph_timing.py,
#: bag_rate_hz): the bag is what the lab publishes from
REALTIME_GRAPH_PRIORITY = 5
#: ... and the graph's other nodes (analysis, profile: a live view, a 2 Hz command stream) at
#: normal policy with this nice value. Not at SCHED_FIFO: the kernel's tty workers and anything
#: else at normal priority would then wait for them too; at SCHED_FIFO 5 the analysis node's
#: ~20 % of a core put driver_node's frame-to-topic p99 at 2.4 ms against 1.2 ms niced
#: (500 Hz; bench/graph_timing.py, suspect analysis_fifo)
REALTIME_GRAPH_NICE = 10
REALTIME_FIFO_NODES = frozenset({'recorder_node'})


def realtime_priority_of(node: str, priority: int) -> int:
    """The realtime_priority parameter of ``node`` under ``--realtime priority`` (0: off)."""
    if priority <= 0 or node not in REALTIME_NODES:
        return 0
    return max(1, priority + REALTIME_NODES[node])


def graph_scheduling(node: str, priority: int) -> tuple[int, int]:
    """(SCHED_FIFO priority, nice) of the whole process of ``node`` under ``--realtime priority``
    (0: off): the recorder at :data:`REALTIME_GRAPH_PRIORITY`, the other nodes without a
    real-time thread at nice :data:`REALTIME_GRAPH_NICE`, (0, 0) for the rest."""
    if priority <= 0 or node in REALTIME_NODES:
        return 0, 0
    if node in REALTIME_FIFO_NODES:
        return REALTIME_GRAPH_PRIORITY, 0
    return 0, REALTIME_GRAPH_NICE


class JobError(RuntimeError):
    """The job cannot start or complete (names the missing executable, file or node)."""


# --- locating installed things (AMENT_PREFIX_PATH, as ros2 run does) -----------------------
def prefixes() -> list[Path]:
    return [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def find_executable(package: str, name: str) -> Path:
    """``<prefix>/lib/<package>/<name>`` for the first prefix that has it."""
    for prefix in prefixes():
        path = prefix / 'lib' / package / name
        if path.is_file() and os.access(path, os.X_OK):
            return path
    raise JobError(f'executable {package}/{name} not found under AMENT_PREFIX_PATH '
                   f'(build the workspace and source scripts/env.sh)')


def find_share(package: str) -> Path | None:
    for prefix in prefixes():
        path = prefix / 'share' / package
        if path.is_dir():
            return path
    return None


#: the variable Fast DDS 2.x (Jazzy's rmw_fastrtps_cpp) reads its default XML profile from
DDS_PROFILE_VAR = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def dds_profile_default(env: MutableMapping[str, str]) -> Path | None:
    """Point ``env`` at batwing's Fast DDS profile (``share/batwing_bringup/config/fastdds.xml``:
    longer initial announcements, so that nodes starting together see each other within a
    second instead of at the 3 s periodic announcement) unless the user set a profile of their
    own or another RMW than Fast DDS. Returns the profile in effect, None when there is none."""
    rmw = env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') or 'rmw_fastrtps_cpp'
    if env.get(DDS_PROFILE_VAR):
        return Path(env[DDS_PROFILE_VAR])
    share = find_share('batwing_bringup')
    profile = share / 'config' / 'fastdds.xml' if share is not None else None
    if not rmw.startswith('rmw_fastrtps') or profile is None or not profile.is_file():
        return None
    env[DDS_PROFILE_VAR] = str(profile)
    return profile


def find_params_file(package: str, node: str) -> Path | None:
    """The YAML file in ``share/<package>/config`` with a section for ``node``."""
    share = find_share(package)
    if share is None or not (share / 'config').is_dir():
        return None
    candidates = sorted((share / 'config').glob('*.yaml'))
    short = node.removesuffix('_node')
    candidates.sort(key=lambda p: (p.stem not in (node, short), p.name))
    for path in candidates:
        try:
            doc = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError):
            continue
        if isinstance(doc, dict) and section_key(doc, node) is not None:
            return path
    return None


# --- configuration ----------------------------------------------------------------------
@dataclass(frozen=True)
class NodeSpec:
    package: str
    executable: str
    name: str


#: [s] how long batwing-run watches its domain for another batwing graph, from its probe's
#: start to its driver's first transition (main_job): Fast DDS announces a participant every
#: 3 s after its first few announcements, so one that missed those is seen up to 3 s late
#: (here, quiet machine: a LIGHT job's nodes were each seen 0.05-2.4 s after a new
#: participant's start); 1 s more for a loaded machine
DOMAIN_WATCH_S = 4.0


@dataclass(frozen=True)
class JobConfig:
    duration_s: float = 15.0
    stop_timeout_s: float = 10.0
    progress_period_s: float = 1.0
    startup_timeout_s: float = 120.0
    nodes: tuple[NodeSpec, ...] = ()
    config_file: Path | None = None
    domain_probe_s: float = DOMAIN_WATCH_S
    link_timeout_s: float = 60.0
    viewer_nodes: tuple[NodeSpec, ...] = ()   # started with --viewer (launch: viewer:=true)

    def with_viewer(self) -> JobConfig:
        """The graph with the viewer's nodes, started before flap_profile."""
        nodes = [n for n in self.nodes if n.name != 'flap_profile']
        nodes += [v for v in self.viewer_nodes if v not in nodes]
        nodes += [n for n in self.nodes if n.name == 'flap_profile']
        return replace(self, nodes=tuple(nodes))

    @classmethod
    def load(cls, path: Path | None) -> JobConfig:
        if path is None:
            share = find_share('batwing_bringup')
            path = share / 'config' / 'main_job.yaml' if share else None
        if path is None or not path.is_file():
            raise JobError(f'main job configuration {path} not found')
        doc = yaml.safe_load(path.read_text()) or {}
        job = (doc.get('batwing_run') or {}).get('ros__parameters') or {}
        nodes = _node_specs(path, job, 'nodes')
        if not nodes:
            raise JobError(f'{path}: batwing_run.nodes is empty')
        return cls(float(job.get('duration_s', 15.0)), float(job.get('stop_timeout_s', 10.0)),
                   float(job.get('progress_period_s', 1.0)),
                   float(job.get('startup_timeout_s', 120.0)), tuple(nodes), path,
                   float(job.get('domain_probe_s', DOMAIN_WATCH_S)),
                   float(job.get('link_timeout_s', 60.0)),
                   _node_specs(path, job, 'viewer_nodes'))


def _node_specs(path: Path, job: dict, key: str) -> tuple[NodeSpec, ...]:
    specs = []
    for entry in job.get(key) or []:
        pkg, _, exe = str(entry).partition('/')
        if not pkg or not exe:
            raise JobError(f'{path}: batwing_run.{key} entry {entry!r} is not '
                           f'package/executable')
        specs.append(NodeSpec(pkg, exe, exe))
    return tuple(specs)


def viewer_url() -> str:
    """``ws://host:port`` of foxglove_node as its installed parameter file configures it."""
    host, port = '127.0.0.1', 8765
    path = find_params_file('batwing_bringup', 'foxglove_node')
    if path is not None:
        try:
            p = node_parameters(yaml.safe_load(path.read_text()) or {}, 'foxglove_node')
            host, port = str(p.get('host', host)), int(p.get('port', port))
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
            pass
    return f'ws://{host}:{port}'


# --- the domain ---------------------------------------------------------------------------
def default_domain_id(uid: int | None = None) -> int:
    """The job's ROS_DOMAIN_ID when none is set: ``(42 + uid) % 102``, one per user of a machine
    (root: 42 as before; uids 1000, 1001, ...: 22, 23, ...; two uids share one only when
    they are a multiple of 102 apart)."""
    return (42 + (os.getuid() if uid is None else uid)) % (DOMAIN_ID_MAX + 1)


def parse_domain_id(text: str, what: str) -> int:
    """A ROS_DOMAIN_ID from ``text``; JobError naming ``what`` and the value if it is none."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= DOMAIN_ID_LIMIT:
        raise JobError(f'{what}={text!r}: a ROS domain id is an integer in '
                       f'0..{DOMAIN_ID_LIMIT} (0..{DOMAIN_ID_MAX} on every host)')
    return value


#: RTPS's port mapping (the DDS interoperability spec, every vendor): a participant of domain d
#: with participant id i listens on PB + DG d + 10 + 2 i (metatraffic) and + 11 + 2 i (user
#: unicast); multicast, which LOCALHOST does not use, on PB + DG d (+ 1)
RTPS_PORT_BASE, RTPS_DOMAIN_GAIN = 7400, 250


def udp_ports_bound(exclude_inodes: frozenset[int] = frozenset(),
                    tables: Sequence[str] = ('/proc/net/udp', '/proc/net/udp6')) -> set[int]:
    """The local UDP ports with a bound socket in this network namespace, but those of the
    sockets ``exclude_inodes``; OSError if the tables cannot be read."""
    ports = set()
    for table in tables:
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except FileNotFoundError:
            continue          # no IPv6
        for line in lines:
            f = line.split()
            if len(f) > 9 and int(f[9]) not in exclude_inodes:
                ports.add(int(f[1].rsplit(':', 1)[1], 16))
    return ports


def own_socket_inodes() -> frozenset[int]:
    """The inodes of this process's sockets (/proc/self/fd)."""
    out = set()
    for fd in os.listdir('/proc/self/fd'):
        try:
            link = os.readlink(f'/proc/self/fd/{fd}')
        except OSError:
            continue
        if link.startswith('socket:['):
            out.add(int(link[8:-1]))
    return frozenset(out)


def domain_alone(domain: int, env: Mapping[str, str],
                 own: frozenset[int] | None = None) -> bool:
    """True if no other DDS participant can be on ``domain``: discovery stays on this host
    (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, no ``ROS_STATIC_PEERS``) and no other
    process of this network namespace holds a port of the domain (:data:`RTPS_PORT_BASE`).
    False when that cannot be told (another range, static peers, no /proc): the probe then
    listens its whole window. Lets batwing-run skip the window on an empty domain. ``own``:
    the sockets that are this process's (default :func:`own_socket_inodes`)."""
    if env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '').upper() != 'LOCALHOST' \
            or env.get('ROS_STATIC_PEERS', '').strip():
        return False
    base = RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * domain
    try:
        bound = udp_ports_bound(own_socket_inodes() if own is None else own)
    except (OSError, ValueError):
        return False
    return not any(base <= port < base + RTPS_DOMAIN_GAIN for port in bound)


def other_graph(node_names: Sequence[str], own: str = 'batwing_run',
                allowed: frozenset[str] = frozenset(),
                started: frozenset[str] = frozenset()) -> list[str]:
    """The batwing nodes in ``node_names`` (a domain's node list, with this job's own ``own``
    node in it once) that belong to another graph; empty if there is none. ``allowed``: nodes
    this job expects on another host (``--remote-driver``: driver_node, once); ``started``:
    the nodes this job has started itself (each of them, seen twice, is another graph's)."""
    names = list(node_names)
    once = allowed | started
    others = sorted({n for n in names if n in BATWING_NODE_NAMES and n != own
                     and not (n in once and names.count(n) == 1)})
    if names.count(own) > 1:
        others.insert(0, own)
    return others


def refusal(domain: int, others: Sequence[str]) -> str:
    """The one line batwing-run refuses to start with when ``others`` run on ``domain``."""
    alt = (domain + 1) % (DOMAIN_ID_MAX + 1)
    return (f'another batwing graph is on ROS_DOMAIN_ID={domain} ({", ".join(others)}): its '
            f'driver would follow this job\'s commands; stop it, or pick another domain: '
            f'ROS_DOMAIN_ID={alt} ./run.sh or batwing-run --domain {alt}')


# --- the output folder ---------------------------------------------------------------------
def make_run_dir(out: Path, stamp: str) -> Path:
    """Create ``out/<stamp>`` (``.1``, ``.2``, ... if taken); JobError naming the path if
    ``out`` is a file, read-only or otherwise unusable."""
    out = Path(out)
    run_dir = (out / stamp).absolute()
    suffix = 1
    while run_dir.exists():
        run_dir = run_dir.with_name(f'{stamp}.{suffix}')
        suffix += 1
    try:
        run_dir.mkdir(parents=True)
        (run_dir / 'logs').mkdir()
    except OSError as exc:
        reason = exc.strerror or str(exc)
        if exc.errno in (errno.EEXIST, errno.ENOTDIR) or (out.exists() and not out.is_dir()):
            reason = 'not a directory'
        raise JobError(f'--out {out}: cannot create {run_dir} ({reason})') from None
    return run_dir


# --- child processes ------------------------------------------------------------------------
@dataclass
class Child:
    spec: NodeSpec
    cmd: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    params_file: Path | None = None
    returncode: int | None = None
    killed: bool = False
    sched_fifo: int = 0        # > 0: the whole process at this SCHED_FIFO priority (--realtime)
    nice: int = 0              # the whole process at this nice value (--realtime)
    _log: Any = field(default=None, repr=False)

    def start(self, env: dict[str, str]) -> None:
        """Start the node in its own session, tied to this process (call from the main thread:
        the kernel sends SIGTERM to the child when the thread that started it exits, so a
        batwing-run killed by SIGKILL takes its nodes with it and the driver stops the motors)."""
        self._log = self.log_path.open('wb')
        self.proc = subprocess.Popen(self.cmd, env=env, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True,
                                     preexec_fn=lifeline.preexec(signal.SIGTERM, self.nice))
        if self.sched_fifo:
            # set on the process just exec'd, before its interpreter has started a thread:
            # every thread it starts inherits it
            try:
                os.sched_setscheduler(self.proc.pid, os.SCHED_FIFO,
                                      os.sched_param(self.sched_fifo))
            except OSError as exc:
                print(f'batwing-run: WARNING: {self.spec.name} not at SCHED_FIFO '
                      f'{self.sched_fifo} ({exc.strerror}); it runs at normal priority',
                      file=sys.stderr, flush=True)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        """SIGINT/SIGTERM to the node only (it stops what it started, e.g. the driver its
        hardware-free rig, as under ros2 launch); SIGKILL to its whole process group."""
        if not self.alive():
            return
        try:
            if sig == signal.SIGKILL:
                os.killpg(self.proc.pid, sig)
            else:
                self.proc.send_signal(sig)
        except ProcessLookupError:
            pass

    def finish(self) -> None:
        if self.proc is not None:
            self.returncode = self.proc.poll()
        if self._log is not None:
            try:
                self._log.close()
            except OSError:      # a full disk: what could not be flushed is lost
                pass

    def tail(self, n: int = 15) -> str:
        try:
            return '\n'.join(self.log_path.read_text(errors='replace').splitlines()[-n:])
        except OSError:
            return ''


#: the order batwing-run stops the graph in, stage by stage (None: every node no stage names):
#: the command source; the rig (its motors stop, its samples end); their consumers, each
#: taking what is queued for it (the twin a sample for each of the rig's last ones); the
#: recorder last, so that the bag holds every message the graph published
STOP_ORDER: tuple[tuple[str, ...] | None, ...] = (
    ('flap_profile',), ('driver_node',), None, ('recorder_node',))


def stop_stages(children: Sequence[Child], order: Sequence[tuple[str, ...] | None] = STOP_ORDER
                ) -> list[list[Child]]:
    """The children in their stop stages (``order``), empty stages left out."""
    named = {n for stage in order if stage for n in stage}
    stages = [[c for c in children
               if (c.spec.name in stage if stage is not None else c.spec.name not in named)]
              for stage in order]
    return [g for g in stages if g]


def stop_children(children: Sequence[Child], timeout_s: float,
                  order: Sequence[tuple[str, ...] | None] = STOP_ORDER) -> None:
    """Stop the children stage by stage (:data:`STOP_ORDER`): SIGINT a stage's, wait for
    them, SIGKILL one still running ``timeout_s`` after its SIGINT; then the next stage."""
    for group in stop_stages(children, order):
        for c in group:
            c.signal(signal.SIGINT)
        deadline = time.monotonic() + timeout_s
        for c in group:
            if c.proc is None:
                continue
            try:
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.signal(signal.SIGKILL)
                c.killed = True
                c.proc.wait(timeout=5)
    for c in children:
        c.finish()


# --- verdicts: what the job saw, judged (one PROBLEM line each) ------------------------------
def link_problem(port: str | None, link_up_seen: bool, last_status: Any) -> str | None:
    """A problem when the rig link never came up (a wrong ``--port``: no rig data)."""
    if link_up_seen:
        return None
    where = 'the hardware-free rig' if port in (None, '', 'hardware-free') else port
    if last_status is None:
        seen = 'no RigStatus from driver_node'
    else:
        seen = f'link {LINK_NAMES.get(last_status.link_state, last_status.link_state)}'
        if getattr(last_status, 'last_error', ''):
            seen += f": {last_status.last_error}"
    return f'the rig link never came up on {where} ({seen}); no rig data recorded'


def recorder_problem(level: int | None, message: str) -> str | None:
    """A problem when recorder_node reports ERROR on /diagnostics (e.g. 'write failed: ...')."""
    if level is None or level < DIAG_ERROR:
        return None
    return f'recorder_node reports ERROR: {message or "(no message)"}'


# --- the bag, the summary ---------------------------------------------------------------------
def topic_rates(bag: Path) -> dict[str, tuple[int, float | None]]:
    """Per topic: message count and mean rate over its own span (first to last message):
    batwing_analysis.bagio.topic_rates, the one bag reader (a BagError for a bad bag)."""
    from batwing_analysis.bagio import topic_rates as rates
    return rates(bag)


def rig_samples_recorded(bag: Path, topic: str = topics.full(topics.MOTOR_CURRENTS)) -> int:
    """How many rig samples the closed bag holds (0 without a readable metadata.yaml)."""
    try:
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        return sum(t['message_count'] for t in meta['topics_with_message_count']
                   if t['topic_metadata']['name'] == topic)
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return 0


def bag_summary(bag: Path) -> dict[str, Any]:
    """Counts, rates (over each topic's span) and size of the bag."""
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    duration = meta['duration']['nanoseconds'] / 1e9
    rates = topic_rates(bag)
    topics = {}
    for t in meta['topics_with_message_count']:
        name = t['topic_metadata']['name']
        rate = rates.get(name, (0, None))[1]
        topics[name] = {'type': t['topic_metadata']['type'], 'count': t['message_count'],
                        'rate_hz': round(rate, 2) if rate else None}
    size = sum(f.stat().st_size for f in bag.iterdir() if f.is_file())
    return {'path': str(bag), 'duration_s': round(duration, 3),
            'message_count': meta['message_count'], 'size_bytes': size, 'topics': topics,
            'custom_data_keys': sorted((meta.get('custom_data') or {}).keys())}


def format_summary(doc: dict[str, Any]) -> str:
    lines = [f"batwing-run {doc['status']}: {doc['run_dir']}",
             f"  ran {doc['ran_s']:.1f} s (asked {doc['duration_s']:.1f} s), stopped in "
             f"{doc['stop_s']:.2f} s; nodes: " + ', '.join(
                 f"{n['name']}={n['returncode']}" + (' (killed)' if n['killed'] else '')
                 for n in doc['nodes'])]
    if doc.get('stopped_by'):
        lines.append(f"  stopped early by {doc['stopped_by']}")
    bag = doc.get('bag')
    if bag:
        lines.append(f"  bag {bag['path']}: {bag['message_count']} messages, "
                     f"{bag['duration_s']:.1f} s, {bag['size_bytes'] / 1e6:.2f} MB")
        for name, t in sorted(bag['topics'].items()):
            lines.append(f"    {name:38s} {t['count']:7d}  {t['rate_hz'] or 0:8.2f} Hz  "
                         f"{t['type']}")
    if doc.get('report'):
        lines.append(f"  report {doc['report']} (batwing-analyze exit {doc['report_status']})")
        for ln in (doc.get('report_output') or '').splitlines()[-8:]:
            lines.append(f'    {ln}')
    for note in doc.get('notes', []):
        lines.append(f'  note: {note}')
    for problem in doc.get('problems', []):
        lines.append(f'  PROBLEM: {problem}')
    return '\n'.join(lines)


def write_files(directory: Path, files: dict[str, str]) -> list[str]:
    """Write each ``name -> text`` into ``directory``; one line per file that could not be
    written (a full disk, a read-only folder), never an exception."""
    failed = []
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return [f'could not write {directory} ({exc.strerror or exc}): '
                f'{", ".join(files)} not saved']
    for name, text in files.items():
        path = directory / name
        try:
            with path.open('w', encoding='utf-8') as fh:
                fh.write(text)
        except OSError as exc:
            failed.append(f'could not write {path} ({exc.strerror or exc})')
    return failed


def summary_files(doc: dict[str, Any], text: str) -> dict[str, str]:
    return {'summary.txt': text + '\n', 'summary.json': json.dumps(doc, indent=1)}
