"""The machine's pacing floor, shared by the timing benchmarks (not a benchmark itself).

A bare Python loop in a process of its own (no ROS, no I/O) sleeping with ``time.sleep`` to each
sample time t0 + k / rate, as sim_node's publisher thread and a serial reader wait: how late
each wake-up comes after its sample time, the wake-up instants and the loop's CPU time. Start it
with :func:`start_sleep_loop` (to run it beside a measurement) and collect it with
:func:`collect_sleep_loop`, or do both with :func:`sleep_loop`.
"""

from __future__ import annotations

import json
import subprocess
import sys

SLEEP_LOOP = r'''
import json, sys, time
rate, seconds = float(sys.argv[1]), float(sys.argv[2])
period = int(round(1e9 / rate))
t0 = time.monotonic_ns()
k, late, walls = 1, [], []
end = t0 + int(seconds * 1e9)
c0 = time.process_time()
while True:
    target = t0 + k * period
    now = time.monotonic_ns()
    if now < target:
        time.sleep(min((target - now) * 1e-9, 0.05))
        continue
    if now > end:
        break
    late.append(now - target)
    walls.append(time.monotonic_ns())
    k += 1
print(json.dumps({'late_ns': late, 'wall_ns': walls,
                  'cpu_s': time.process_time() - c0, 'wall_s': seconds}))
'''


def start_sleep_loop(rate_hz: float, seconds: float) -> subprocess.Popen:
    """Start the loop at rate_hz for seconds in a child process."""
    return subprocess.Popen([sys.executable, '-c', SLEEP_LOOP, str(rate_hz), str(seconds)],
                            stdout=subprocess.PIPE, text=True)


def collect_sleep_loop(proc: subprocess.Popen, seconds: float) -> dict:
    """Its result: ``late_ns`` and ``wall_ns`` per wake-up, ``cpu_s``, ``wall_s``."""
    stdout, _ = proc.communicate(timeout=seconds + 30.0)
    if proc.returncode != 0:
        raise RuntimeError(f'sleep-loop floor failed with status {proc.returncode}')
    return json.loads(stdout.strip().splitlines()[-1])


def sleep_loop(rate_hz: float, seconds: float) -> dict:
    """Run the loop and return its result (:func:`collect_sleep_loop`)."""
    return collect_sleep_loop(start_sleep_loop(rate_hz, seconds), seconds)


# --- the compiled floor: a C clock_nanosleep loop, normal or SCHED_FIFO ----------------------
#: Paced like the Python loop above (due samples at once after a late wake-up), in C: what the
#: kernel and the machine give any thread, with no interpreter in the way. As cyclictest does:
#: an absolute CLOCK_MONOTONIC sleep to each sample time, the delay read at once after waking,
#: memory locked at SCHED_FIFO. Prints ``<policy> <cpu_s>`` then one delay [ns] per sample.
C_LOOP = r'''
#define _GNU_SOURCE
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <time.h>

static long long now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 4) { fprintf(stderr, "usage: floor RATE_HZ SECONDS FIFO_PRIORITY\n"); return 2; }
    double rate = atof(argv[1]), seconds = atof(argv[2]);
    int prio = atoi(argv[3]);
    const char *policy = "normal";
    long long period = (long long)(1e9 / rate + 0.5);
    long n = (long)(seconds * rate) + 16;
    long long *late = malloc(n * sizeof *late);
    if (!late) return 3;
    memset(late, 0, n * sizeof *late);            /* touched before the loop */
    if (prio > 0) {
        struct sched_param sp = { .sched_priority = prio };
        policy = sched_setscheduler(0, SCHED_FIFO, &sp) == 0 ? "SCHED_FIFO" : "refused";
        mlockall(MCL_CURRENT | MCL_FUTURE);
    }
    long long t0 = now_ns(), end = t0 + (long long)(seconds * 1e9);
    long k = 1, i = 0;
    for (;;) {
        long long target = t0 + k * period;
        struct timespec ts = { target / 1000000000LL, target % 1000000000LL };
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
        long long now = now_ns();
        if (now > end || i >= n) break;
        while (target <= now && i < n) { late[i++] = now - target; k++; target += period; }
    }
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    printf("%s %.6f\n", policy, ru.ru_utime.tv_sec + ru.ru_stime.tv_sec
           + 1e-6 * (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec));
    for (long j = 0; j < i; j++) printf("%lld\n", late[j]);
    return 0;
}
'''


def compiled_loop_path(source: str = C_LOOP) -> str | None:
    """A C loop built with ``cc`` (cached per source in the temp directory); None: no cc."""
    import hashlib
    import os
    import shutil
    import tempfile
    cc = shutil.which('cc') or shutil.which('gcc')
    if cc is None:
        return None
    tag = hashlib.sha256(source.encode()).hexdigest()[:12]
    exe = os.path.join(tempfile.gettempdir(), f'batwing-floor-{tag}')
    if not os.access(exe, os.X_OK):
        src = exe + '.c'
        with open(src, 'w') as fh:
            fh.write(source)
        subprocess.run([cc, '-O2', '-o', exe + '.tmp', src], check=True, capture_output=True)
        os.replace(exe + '.tmp', exe)
    return exe


def start_compiled_loop(rate_hz: float, seconds: float, fifo_priority: int = 0,
                        pty: bool = False) -> subprocess.Popen:
    """Start the C loop (``fifo_priority`` > 0: SCHED_FIFO, memory locked; ``pty``: the
    pseudo-terminal loop :data:`C_PTY_LOOP`); RuntimeError without a C compiler."""
    exe = compiled_loop_path(C_PTY_LOOP if pty else C_LOOP)
    if exe is None:
        raise RuntimeError('no C compiler (cc) for the compiled floor')
    return subprocess.Popen([exe, repr(float(rate_hz)), repr(float(seconds)),
                             str(int(fifo_priority))], stdout=subprocess.PIPE, text=True)


def collect_compiled_loop(proc: subprocess.Popen, seconds: float) -> dict:
    """Its result: ``late_ns`` per sample (in sample order), ``policy`` (``normal``,
    ``SCHED_FIFO`` or ``refused``), ``cpu_s``, ``wall_s``."""
    stdout, _ = proc.communicate(timeout=seconds + 30.0)
    if proc.returncode != 0:
        raise RuntimeError(f'compiled floor failed with status {proc.returncode}')
    lines = stdout.split('\n')
    policy, cpu = lines[0].split()
    return {'policy': policy, 'cpu_s': float(cpu), 'wall_s': seconds,
            'late_ns': [int(x) for x in lines[1:] if x]}


#: The pseudo-terminal's floor: the same pacing in a writer process that writes its clock (8
#: bytes) to a pty master at each sample time, and a reader on the slave (raw mode) that
#: reads it; both at SCHED_FIFO when asked. A pty hands written bytes to the reader through a
#: kernel worker thread (tty_flip_buffer_push -> a kworker at normal priority), so under load
#: this is the floor of any reader of the hardware-free rig, whatever its own priority.
#: Prints ``<policy> <cpu_s>`` then one latency [ns] (write -> read) per sample.
C_PTY_LOOP = r'''
#define _GNU_SOURCE
#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

static long long now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 4) { fprintf(stderr, "usage: pty RATE_HZ SECONDS FIFO_PRIORITY\n"); return 2; }
    double rate = atof(argv[1]), seconds = atof(argv[2]);
    int prio = atoi(argv[3]);
    const char *policy = "normal";
    int m = posix_openpt(O_RDWR | O_NOCTTY);
    if (m < 0 || grantpt(m) || unlockpt(m)) return 3;
    int s = open(ptsname(m), O_RDWR | O_NOCTTY);
    if (s < 0) return 3;
    struct termios tio;
    tcgetattr(s, &tio);
    cfmakeraw(&tio);
    tcsetattr(s, TCSANOW, &tio);
    if (prio > 0) {
        struct sched_param sp = { .sched_priority = prio };
        policy = sched_setscheduler(0, SCHED_FIFO, &sp) == 0 ? "SCHED_FIFO" : "refused";
        mlockall(MCL_CURRENT | MCL_FUTURE);
    }
    long long period = (long long)(1e9 / rate + 0.5);
    long n = (long)(seconds * rate) + 16;
    long long *lat = malloc(n * sizeof *lat);
    if (!lat) return 3;
    memset(lat, 0, n * sizeof *lat);
    pid_t pid = fork();
    if (pid == 0) {                 /* the writer (inherits the policy) */
        long long t0 = now_ns(), end = t0 + (long long)(seconds * 1e9);
        for (long k = 1;; k++) {
            long long target = t0 + k * period;
            struct timespec ts = { target / 1000000000LL, target % 1000000000LL };
            clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
            long long t = now_ns();
            if (t > end) break;
            if (write(m, &t, sizeof t) != sizeof t) break;
        }
        _exit(0);
    }
    close(m);
    long i = 0;
    unsigned char buf[4096];
    size_t have = 0;
    for (;;) {
        struct timespec to = { 0, 0 };
        (void)to;
        ssize_t r = read(s, buf + have, sizeof buf - have);
        long long t = now_ns();
        if (r <= 0) break;
        have += (size_t)r;
        size_t off = 0;
        while (have - off >= 8 && i < n) {
            long long w;
            memcpy(&w, buf + off, 8);
            lat[i++] = t - w;
            off += 8;
        }
        memmove(buf, buf + off, have - off);
        have -= off;
        if (waitpid(pid, NULL, WNOHANG) == pid && have < 8) {
            /* the writer is done: drain what is left without blocking */
            fcntl(s, F_SETFL, O_NONBLOCK);
        }
    }
    waitpid(pid, NULL, 0);
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    printf("%s %.6f\n", policy, ru.ru_utime.tv_sec + ru.ru_stime.tv_sec
           + 1e-6 * (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec));
    for (long j = 0; j < i; j++) printf("%lld\n", lat[j]);
    return 0;
}
'''
