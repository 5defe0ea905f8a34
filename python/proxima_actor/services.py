"""The run's iceoryx2 services (``protocol/src/services/``): names, every setting, one
``open_*`` function per service and the typed ports an actor uses.

iceoryx2 fixes a service's settings when the first process creates it and checks, on
every later open, the settings the opener names; so this module names every setting the
Rust side names, with the same values (checked against the Rust constants by
``python/tests/test_wire.py``), and any process may start first.
"""

from __future__ import annotations

import ctypes
from typing import Optional

import numpy as np

import iceoryx2 as iox

from . import spec as spec_mod
from .wire import (
    COMMAND_REFILL,
    COMMAND_STOP,
    PROTOCOL_VERSION,
    ControlMessage,
    RolloutHeader,
    RolloutLayout,
    WeightsHeader,
)


class ProtocolError(RuntimeError):
    """A service could not be opened, or a message broke the protocol."""


class Names:
    """``services::names``."""

    RUN_SPEC = "proxima/run_spec"
    WEIGHTS = "proxima/weights"
    ROLLOUTS = "proxima/rollouts"
    CONTROL = "proxima/control"
    ROLLOUT_READY = "proxima/rollout_ready"
    WEIGHTS_READY = "proxima/weights_ready"
    EVAL_REQUESTS = "proxima/eval_requests"
    EVAL_RESULTS = "proxima/eval_results"


class Settings:
    """``services::settings``."""

    MAX_ACTORS = 64
    EXTRA_PARTICIPANTS = 8
    MAX_NODES = MAX_ACTORS + EXTRA_PARTICIPANTS
    BROADCAST_MAX_SUBSCRIBERS = MAX_ACTORS + EXTRA_PARTICIPANTS
    RUN_SPEC_MAX_PUBLISHERS = 2
    RUN_SPEC_MAX_BYTES = spec_mod.MAX_RUN_SPEC_BYTES
    WEIGHTS_MAX_PUBLISHERS = 2
    WEIGHTS_MAX_BORROWED = 1
    ROLLOUT_MAX_PUBLISHERS = MAX_ACTORS + 2
    ROLLOUT_MAX_SUBSCRIBERS = 2
    ROLLOUT_BUFFER = 64
    ROLLOUT_MAX_BORROWED = 4
    CONTROL_MAX_PUBLISHERS = 4
    ROLLOUT_READY_MAX_NOTIFIERS = ROLLOUT_MAX_PUBLISHERS
    ROLLOUT_READY_MAX_LISTENERS = 4
    WEIGHTS_READY_MAX_NOTIFIERS = 8
    WEIGHTS_READY_MAX_LISTENERS = MAX_ACTORS + EXTRA_PARTICIPANTS
    EVAL_REQUESTS_MAX_PUBLISHERS = 2
    EVAL_REQUESTS_MAX_SUBSCRIBERS = BROADCAST_MAX_SUBSCRIBERS
    EVAL_RESULTS_MAX_PUBLISHERS = ROLLOUT_MAX_PUBLISHERS
    EVAL_RESULTS_MAX_SUBSCRIBERS = ROLLOUT_MAX_SUBSCRIBERS
    EVAL_RESULTS_BUFFER = 8
    EVAL_RESULTS_MAX_BORROWED = 4


def _name(name: str):
    return iox.ServiceName.new(name)


def _open(run: str, name: str, build):
    try:
        return build().open_or_create()
    except Exception as e:
        raise ProtocolError(f"run '{run}': cannot open service {name}: {e!r}") from None


def open_run_spec_service(node, run: str):
    """``[u8]``, history 1, buffer 1, borrowed 1, safe overflow on."""
    return _open(
        run,
        Names.RUN_SPEC,
        lambda: node.service_builder(_name(Names.RUN_SPEC))
        .publish_subscribe(iox.Slice[ctypes.c_uint8])
        .max_publishers(Settings.RUN_SPEC_MAX_PUBLISHERS)
        .max_subscribers(Settings.BROADCAST_MAX_SUBSCRIBERS)
        .max_nodes(Settings.MAX_NODES)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(True),
    )


def open_weights_service(node, run: str):
    """``[f32]`` + :class:`WeightsHeader`, history 1, buffer 1, borrowed 1, safe overflow on."""
    return _open(
        run,
        Names.WEIGHTS,
        lambda: node.service_builder(_name(Names.WEIGHTS))
        .publish_subscribe(iox.Slice[ctypes.c_float])
        .user_header(WeightsHeader)
        .max_publishers(Settings.WEIGHTS_MAX_PUBLISHERS)
        .max_subscribers(Settings.BROADCAST_MAX_SUBSCRIBERS)
        .max_nodes(Settings.MAX_NODES)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(Settings.WEIGHTS_MAX_BORROWED)
        .enable_safe_overflow(True),
    )


def open_rollouts_service(node, run: str):
    """``[f32]`` + :class:`RolloutHeader`, no history, buffer 8, borrowed 4, no overflow."""
    return _open(
        run,
        Names.ROLLOUTS,
        lambda: node.service_builder(_name(Names.ROLLOUTS))
        .publish_subscribe(iox.Slice[ctypes.c_float])
        .user_header(RolloutHeader)
        .max_publishers(Settings.ROLLOUT_MAX_PUBLISHERS)
        .max_subscribers(Settings.ROLLOUT_MAX_SUBSCRIBERS)
        .max_nodes(Settings.MAX_NODES)
        .history_size(0)
        .subscriber_max_buffer_size(Settings.ROLLOUT_BUFFER)
        .subscriber_max_borrowed_samples(Settings.ROLLOUT_MAX_BORROWED)
        .enable_safe_overflow(False),
    )


def open_control_service(node, run: str):
    """:class:`ControlMessage`, history 1, buffer 1, borrowed 1, safe overflow on."""
    return _open(
        run,
        Names.CONTROL,
        lambda: node.service_builder(_name(Names.CONTROL))
        .publish_subscribe(ControlMessage)
        .max_publishers(Settings.CONTROL_MAX_PUBLISHERS)
        .max_subscribers(Settings.BROADCAST_MAX_SUBSCRIBERS)
        .max_nodes(Settings.MAX_NODES)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(True),
    )


def open_rollout_ready_service(node, run: str):
    return _open(
        run,
        Names.ROLLOUT_READY,
        lambda: node.service_builder(_name(Names.ROLLOUT_READY))
        .event()
        .max_notifiers(Settings.ROLLOUT_READY_MAX_NOTIFIERS)
        .max_listeners(Settings.ROLLOUT_READY_MAX_LISTENERS)
        .max_nodes(Settings.MAX_NODES),
    )


def open_weights_ready_service(node, run: str):
    return _open(
        run,
        Names.WEIGHTS_READY,
        lambda: node.service_builder(_name(Names.WEIGHTS_READY))
        .event()
        .max_notifiers(Settings.WEIGHTS_READY_MAX_NOTIFIERS)
        .max_listeners(Settings.WEIGHTS_READY_MAX_LISTENERS)
        .max_nodes(Settings.MAX_NODES),
    )


def _f32_view(ptr: int, n: int) -> np.ndarray:
    """A numpy view of ``n`` f32 at ``ptr`` (shared memory; valid while the sample lives)."""
    if n == 0:
        return np.zeros(0, dtype=np.float32)
    return np.ctypeslib.as_array((ctypes.c_float * n).from_address(ptr))


def _payload_elements(sample, elem_size: int) -> int:
    """Elements in a slice sample. The 0.9.3 bindings report the slice's length in bytes."""
    return sample.payload().len() // elem_size


class RunSpecSubscriber:
    """Receives the newest :class:`~proxima_actor.spec.RunSpec` (``RunSpecSubscriber``)."""

    def __init__(self, node, run: str) -> None:
        self.run = run
        self.service = open_run_spec_service(node, run)
        self.subscriber = self.service.subscriber_builder().buffer_size(1).create()
        self.latest_spec: Optional[spec_mod.RunSpec] = None

    def latest(self) -> Optional[spec_mod.RunSpec]:
        """Drains what arrived; the newest learner incarnation wins. Raises
        :class:`~proxima_actor.spec.SpecError` for a spec that does not decode."""
        newest = None
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                break
            try:
                n = _payload_elements(sample, 1)
                data = ctypes.string_at(sample.payload_ptr, n)
            finally:
                sample.delete()
            s = spec_mod.decode(data)
            if newest is None or s.learner_start_unix_ms >= newest.learner_start_unix_ms:
                newest = s
        if newest is not None:
            self.latest_spec = newest
        return self.latest_spec

    def close(self) -> None:
        self.subscriber.delete()


class WeightsSubscriber:
    """Receives weights into a caller-owned f32 buffer (``WeightsSubscriber``)."""

    def __init__(self, node, run: str) -> None:
        self.run = run
        self.service = open_weights_service(node, run)
        self.subscriber = self.service.subscriber_builder().buffer_size(1).create()
        #: Learner incarnation of the last weights accepted.
        self.learner_start_unix_ms: Optional[int] = None

    def receive_newer(self, newer_than: Optional[int], dst: np.ndarray) -> Optional[int]:
        """Drains every pending sample and copies the newest acceptable one into ``dst``;
        returns its version or None. Newer: no version held, a greater version, or a later
        learner incarnation (which counts from 0 again); earlier incarnations are skipped.
        Each sample's protocol version, length and finiteness are checked first."""
        accepted = None
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                break
            try:
                h = sample.user_header().contents
                version, num_params, stamp = h.version, h.num_params, h.learner_start_unix_ms
                if h.protocol_version != PROTOCOL_VERSION:
                    raise ProtocolError(
                        f"weights of protocol version {h.protocol_version}, this actor speaks "
                        f"{PROTOCOL_VERSION}"
                    )
                n = _payload_elements(sample, 4)
                if num_params != dst.size or n != dst.size:
                    raise ProtocolError(
                        f"weights of {num_params} parameters ({n} sent), the run spec says {dst.size}"
                    )
                if self.learner_start_unix_ms is not None and stamp < self.learner_start_unix_ms:
                    newer = False
                elif self.learner_start_unix_ms is not None and stamp > self.learner_start_unix_ms:
                    newer = True
                else:
                    floor = accepted if accepted is not None else newer_than
                    newer = floor is None or version > floor
                if newer:
                    payload = _f32_view(sample.payload_ptr, n)
                    if not np.isfinite(payload).all():
                        raise ProtocolError(f"weights version {version} hold a non-finite value")
                    dst[:] = payload
                    accepted = version
                    self.learner_start_unix_ms = stamp
            finally:
                sample.delete()
        return accepted

    def close(self) -> None:
        self.subscriber.delete()


class ControlSubscriber:
    """Receives control messages; a stop is sticky (``ControlSubscriber``)."""

    def __init__(self, node, run: str) -> None:
        self.run = run
        self.service = open_control_service(node, run)
        self.subscriber = self.service.subscriber_builder().buffer_size(1).create()
        self.stop: Optional[ControlMessage] = None
        self.refill: Optional[ControlMessage] = None

    def poll(self) -> Optional[ControlMessage]:
        """The newest stop message received so far (None while none came)."""
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                break
            try:
                msg = ControlMessage.from_buffer_copy(sample.payload().contents)
            finally:
                sample.delete()
            if msg.protocol_version != PROTOCOL_VERSION:
                raise ProtocolError(
                    f"a control message of protocol version {msg.protocol_version}, this actor "
                    f"speaks {PROTOCOL_VERSION}"
                )
            if msg.command == COMMAND_STOP:
                self.stop = msg
            elif msg.command == COMMAND_REFILL:
                self.refill = msg
        return self.stop

    def take_refill(self, learner_start_unix_ms: int) -> Optional[int]:
        """The weights version of the newest refill request of that learner incarnation
        received by the last ``poll``, taken once (see ``ControlSubscriber::take_refill``)."""
        msg, self.refill = self.refill, None
        if msg is None or msg.learner_start_unix_ms != learner_start_unix_ms:
            return None
        return msg.reason

    def close(self) -> None:
        self.subscriber.delete()


class Listener:
    """Waits on an event service (weights_ready for actors)."""

    def __init__(self, service) -> None:
        self.service = service
        self.listener = service.listener_builder().create()

    def wait(self, timeout_s: float) -> bool:
        """Blocks up to ``timeout_s`` for a notification and drains the pending ones.
        False on a timeout or when a signal interrupted the wait."""
        try:
            if self.listener.try_wait_all():
                return True
            return bool(self.listener.timed_wait_all(iox.Duration.from_secs_f64(timeout_s)))
        except iox.ListenerWaitError:
            return False  # EINTR: a signal; the caller checks its stop flag

    def close(self) -> None:
        self.listener.delete()


class Notifier:
    def __init__(self, service) -> None:
        self.service = service
        self.notifier = service.notifier_builder().create()

    def notify(self) -> int:
        return self.notifier.notify()

    def close(self) -> None:
        self.notifier.delete()


class RolloutLoan:
    """One loaned rollout in shared memory: ``sections`` are numpy views into it, filled
    with the sentinel of the Rust loan (NaN, zeros from the final observations on)."""

    def __init__(self, publisher: "RolloutPublisher", uninit) -> None:
        self.publisher = publisher
        self.uninit = uninit
        layout = publisher.layout
        self.payload = _f32_view(uninit.payload_ptr, layout.payload_len())
        layout.sentinel_fill(self.payload)
        self.sections = layout.split(self.payload)
        self.header = uninit.user_header().contents
        ctypes.memset(ctypes.addressof(self.header), 0, ctypes.sizeof(RolloutHeader))
        self.header.protocol_version = PROTOCOL_VERSION
        self.header.num_steps = layout.num_steps
        self.header.num_envs = layout.num_envs
        self.header.obs_dim = layout.obs_dim
        self.header.action_dim = layout.action_dim

    def set_episodes(self, returns, lengths) -> int:
        n = len(returns)
        if n > self.publisher.layout.steps_envs:
            raise ProtocolError(f"{n} episodes exceed a rollout's {self.publisher.layout.steps_envs}")
        self.sections["episode_returns"][:n] = returns
        self.sections["episode_returns"][n:] = 0.0
        self.sections["episode_lengths"][:n] = lengths
        self.sections["episode_lengths"][n:] = 0.0
        self.header.num_episodes = n
        return n

    def send(self) -> int:
        """Sends the rollout and notifies rollout_ready; returns the subscribers reached
        (0 when the learner's queue for this actor was full, or no learner listens)."""
        self.sections = None
        self.payload = None
        self.header = None
        sample = self.uninit.assume_init()
        self.uninit = None
        n = sample.send()
        self.publisher.notifier.notify()
        return n

    def discard(self) -> None:
        if self.uninit is not None:
            self.sections = self.payload = self.header = None
            self.uninit.delete()
            self.uninit = None


class RolloutPublisher:
    """Publishes rollouts of one layout (static allocation, one loan at a time, a full
    learner queue drops the rollout: ``BackpressureStrategy::DiscardData``)."""

    def __init__(self, node, run: str, layout: RolloutLayout) -> None:
        self.run = run
        self.layout = layout
        self.service = open_rollouts_service(node, run)
        self.publisher = (
            self.service.publisher_builder()
            .initial_max_slice_len(layout.payload_len())
            .allocation_strategy(iox.AllocationStrategy.Static)
            .max_loaned_samples(1)
            .backpressure_strategy(iox.BackpressureStrategy.DiscardData)
            .create()
        )
        self.ready_service = open_rollout_ready_service(node, run)
        self.notifier = self.ready_service.notifier_builder().create()

    def loan(self) -> RolloutLoan:
        return RolloutLoan(self, self.publisher.loan_slice_uninit(self.layout.payload_len()))

    def close(self) -> None:
        self.notifier.delete()
        self.publisher.delete()
