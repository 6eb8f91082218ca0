"""Kernel confinement of a code process: namespaces, rlimits and a seccomp filter.

Applied by the code process to itself after start-up, in this order: an allowlisted
environment (set by whoever starts the zygote, `child_environment`), new user and network
namespaces (no network, no capabilities over the host's processes; where the zygote may,
it enters the network namespace once and its code processes share it), rlimits (address
space, CPU seconds, file size 0, open files, no core dumps), then a seccomp filter that
refuses, for the rest of the process's life, every syscall that could open or create a
file, reach a socket, start or signal a process, read or write another process's memory,
change the file system or lift a limit. Each layer that a platform lacks (macOS has no
seccomp or namespaces; libseccomp may be missing) is reported as not held, never fatal:
`Layers` says which held, and the run records it in its manifest.
"""

from __future__ import annotations

import ctypes
import errno
import os
import resource
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

# Variables a code process may inherit; everything else (keys, tokens, provider settings,
# proxies) stays behind. PYTHONPATH is set by the caller to find capbench itself.
ENV_ALLOWLIST = ("PATH", "LANG", "LC_ALL", "LC_CTYPE", "TZ", "PYTHONHASHSEED")
FIXED_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
             "HOME": "/nonexistent", "PYTHONDONTWRITEBYTECODE": "1"}
_CLONE_NEWUSER = 0x10000000
_CLONE_NEWNET = 0x40000000
_CLONE_THREAD = 0x00010000
_TIOCSTI = 0x5412
_PR_SET_NO_NEW_PRIVS = 38
_PR_SET_SECCOMP = 22
_SECCOMP_MODE_FILTER = 2
_BPF_INSTRUCTION_BYTES = 8
_O_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
MAX_OPEN_FILES = 32
# Room above what the warmed zygote already maps (numpy, capbench's child modules).
ADDRESS_SPACE_HEADROOM = 768 * 1024**2

# Refused outright: files, sockets, processes, other processes' memory, the file system,
# limits, kernel attack surface. open/openat are refused as a whole (after warm-up the
# process needs no file); prlimit64 only when it sets a limit.
DENIED_SYSCALLS: tuple[str, ...] = (
    "open", "openat", "openat2", "creat", "open_by_handle_at", "name_to_handle_at",
    "memfd_create", "memfd_secret",
    "socket", "socketpair", "connect", "bind", "listen", "accept", "accept4", "sendmsg",
    "sendmmsg", "recvmsg", "recvmmsg",
    "execve", "execveat", "fork", "vfork",
    "ptrace", "process_vm_readv", "process_vm_writev", "process_madvise", "kcmp",
    "pidfd_open", "pidfd_getfd", "pidfd_send_signal",
    "kill", "tkill", "tgkill", "rt_sigqueueinfo", "rt_tgsigqueueinfo",
    "unlink", "unlinkat", "rename", "renameat", "renameat2", "mkdir", "mkdirat", "rmdir",
    "link", "linkat", "symlink", "symlinkat", "chmod", "fchmod", "fchmodat", "chown",
    "fchown", "lchown", "fchownat", "truncate", "ftruncate", "mknod", "mknodat", "utime",
    "utimes", "utimensat", "futimesat", "setxattr", "lsetxattr", "fsetxattr",
    "removexattr", "lremovexattr", "fremovexattr", "chroot", "pivot_root", "mount",
    "umount2", "move_mount", "open_tree", "fsopen", "fsmount", "fsconfig", "fspick",
    "mount_setattr", "swapon", "swapoff", "quotactl", "acct", "fanotify_init",
    "inotify_init", "inotify_init1",
    "setrlimit", "unshare", "setns", "io_uring_setup", "io_uring_enter",
    "io_uring_register", "bpf", "userfaultfd", "perf_event_open", "keyctl", "add_key",
    "request_key", "kexec_load", "kexec_file_load", "init_module", "finit_module",
    "delete_module", "reboot", "sethostname", "setdomainname", "settimeofday",
    "clock_settime", "adjtimex", "clock_adjtime", "syslog", "personality",
    "seccomp", "mbind", "migrate_pages", "move_pages", "set_mempolicy", "lookup_dcookie",
)


@dataclass(frozen=True)
class Layers:
    """Which isolation layers held in a code process (True) or were unavailable (False)."""

    process: bool = True
    environment_allowlist: bool = True
    seccomp: bool = False
    rlimits: bool = False
    user_namespace: bool = False
    network_namespace: bool = False
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def missing(self) -> list[str]:
        return [name for name, held in asdict(self).items() if held is False]


def child_environment(source: Mapping[str, str], python_path: str) -> dict[str, str]:
    """The whole environment of a zygote: the allowlist, fixed values and `python_path`."""
    env = {k: v for k, v in source.items() if k in ENV_ALLOWLIST}
    env.update(FIXED_ENV)
    env["PYTHONPATH"] = python_path
    return env


class SeccompFilter:
    """The filter, compiled once in the zygote to BPF; `load` installs it in the caller.

    Installing the compiled program with prctl costs microseconds, where libseccomp would
    recompile it for every code process (milliseconds).
    """

    def __init__(self) -> None:
        self._program: bytes | None = None
        self.error = ""
        if not sys.platform.startswith("linux"):
            self.error = f"seccomp is Linux-only (this is {sys.platform})"
            return
        try:
            import pyseccomp as sc
        except Exception as exc:  # the package or libseccomp.so.2 is missing
            self.error = f"pyseccomp is unavailable ({type(exc).__name__}: {exc})"
            return
        try:
            read, write = os.pipe()
            try:
                with os.fdopen(write, "wb") as sink:  # small: fits the pipe's buffer
                    _build(sc).export_bpf(sink)
                self._program = _read_all(read)
            finally:
                os.close(read)
        except Exception as exc:
            self.error = f"the seccomp filter could not be built ({exc})"

    def load(self) -> bool:
        """Install the filter for good (no new privileges first, as the kernel requires)."""
        if not self._program:
            return False
        libc = ctypes.CDLL(None, use_errno=True)
        program = ctypes.create_string_buffer(self._program, len(self._program))
        fprog = _SockFprog(len(self._program) // _BPF_INSTRUCTION_BYTES,
                           ctypes.cast(program, ctypes.c_void_p))
        if libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0 or libc.prctl(
                _PR_SET_SECCOMP, _SECCOMP_MODE_FILTER, ctypes.byref(fprog), 0, 0) != 0:
            self.error = f"the seccomp filter could not be loaded: " \
                         f"{os.strerror(ctypes.get_errno())}"
            return False
        return True


class _SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_void_p)]


def _read_all(fd: int) -> bytes:
    chunks = []
    while chunk := os.read(fd, 65536):
        chunks.append(chunk)
    return b"".join(chunks)


def _build(sc: Any) -> Any:
    flt = sc.SyscallFilter(defaction=sc.ALLOW)
    for name in DENIED_SYSCALLS:
        try:
            flt.add_rule(sc.ERRNO(errno.EPERM), name)
        except Exception:  # a syscall this kernel/arch does not have
            continue
    # A new process: clone without CLONE_THREAD; clone3 cannot be filtered by flags, so it
    # fails with ENOSYS and libc falls back to clone.
    flt.add_rule(sc.ERRNO(errno.EPERM), "clone", sc.Arg(0, sc.MASKED_EQ, _CLONE_THREAD, 0))
    flt.add_rule(sc.ERRNO(errno.ENOSYS), "clone3")
    flt.add_rule(sc.ERRNO(errno.EPERM), "prlimit64", sc.Arg(2, sc.NE, 0))
    flt.add_rule(sc.ERRNO(errno.EPERM), "ioctl", sc.Arg(1, sc.EQ, _TIOCSTI))
    return flt


def enter_network_namespace() -> int | None:
    """A new network namespace for this process and every process it forks from now on.

    The zygote calls it once where it may (root, or CAP_SYS_ADMIN): its code processes
    then share one namespace with no interface up, instead of each creating one and the
    kernel tearing it down after (about 0.7 ms of machine CPU per code process, measured).
    Returns a descriptor of the namespace it left (for `leave_network_namespace`), or
    None where it may not enter one.
    """
    if not sys.platform.startswith("linux"):
        return None
    try:
        previous = os.open("/proc/self/ns/net", os.O_RDONLY)
    except OSError:
        return None
    if ctypes.CDLL(None, use_errno=True).unshare(_CLONE_NEWNET) != 0:
        os.close(previous)
        return None
    return previous


def leave_network_namespace(previous: int) -> bool:
    """Back to the network namespace `enter_network_namespace` left (namespaces off)."""
    return ctypes.CDLL(None, use_errno=True).setns(previous, _CLONE_NEWNET) == 0


def enter_namespaces(network: bool) -> tuple[bool, str]:
    """A new user namespace, and a new network namespace too when `network` (Linux, where
    unprivileged ones are allowed)."""
    if not sys.platform.startswith("linux"):
        return False, "no user/network namespaces on this platform"
    flags = _CLONE_NEWUSER | (_CLONE_NEWNET if network else 0)
    if ctypes.CDLL(None, use_errno=True).unshare(flags) == 0:
        return True, ""
    what = "CLONE_NEWUSER|CLONE_NEWNET" if network else "CLONE_NEWUSER"
    return False, f"unshare({what}) failed: {os.strerror(ctypes.get_errno())}"


def apply_rlimits(cpu_s: int) -> bool:
    """Address space, CPU seconds, file size 0, open files, no core; hard = soft."""
    try:
        mapped = _mapped_bytes()
        limits = {
            resource.RLIMIT_CPU: cpu_s,
            resource.RLIMIT_FSIZE: 0,
            resource.RLIMIT_NOFILE: MAX_OPEN_FILES,
            resource.RLIMIT_CORE: 0,
        }
        if mapped is not None:
            limits[resource.RLIMIT_AS] = mapped + ADDRESS_SPACE_HEADROOM
        for which, value in limits.items():
            resource.setrlimit(which, (value, value))
    except (OSError, ValueError):
        return False
    return True


def _mapped_bytes() -> int | None:
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None
