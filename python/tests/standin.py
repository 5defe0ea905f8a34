"""A stand-in learner in Python for tests that need one without the Rust binaries: it
publishes a run spec, weights and stop messages on the run's services."""

import ctypes
import json
import os
import time

import numpy as np

from proxima_actor import policy as pol
from proxima_actor import services as svc
from proxima_actor import spec as specmod
from proxima_actor.run import leave_run, open_node
from proxima_actor.wire import COMMAND_STOP, PROTOCOL_VERSION, ControlMessage


class StandInLearner:
    def __init__(self, run, env_id, arch: dict, num_envs=2, rollout_steps=8, seed=1):
        self.run = run
        self.node = open_node(run, "standin-learner")
        self.stamp = int(time.time() * 1000)
        a = pol.PolicyArch.from_json(json.dumps(arch))
        self.num_params = pol.num_params(pol.param_layout(a))
        kind = "discrete" if a.action.is_discrete else "continuous"
        self.spec = specmod.RunSpec(
            protocol_version=PROTOCOL_VERSION, run_name=run, env_id=env_id, obs_dim=a.obs_dim,
            action=specmod.ActionShape(kind, a.action.size), policy_json=json.dumps(arch),
            num_params=self.num_params, num_actors=1, num_envs=num_envs,
            rollout_steps=rollout_steps, synchronous=False, segments_per_version=1, seed=seed,
            learner_pid=os.getpid(), learner_start_unix_ms=self.stamp)
        self.spec_pub = svc.open_run_spec_service(self.node, run).publisher_builder() \
            .initial_max_slice_len(svc.Settings.RUN_SPEC_MAX_BYTES).max_loaned_samples(1).create()
        self.weights_pub = svc.open_weights_service(self.node, run).publisher_builder() \
            .initial_max_slice_len(self.num_params).max_loaned_samples(1).create()
        self.control_pub = svc.open_control_service(self.node, run).publisher_builder() \
            .max_loaned_samples(1).create()
        self.rollouts = svc.open_rollouts_service(self.node, run).subscriber_builder() \
            .buffer_size(svc.Settings.ROLLOUT_BUFFER).create()
        self.wake = svc.Notifier(svc.open_weights_ready_service(self.node, run))
        data = specmod.encode(self.spec)
        s = self.spec_pub.loan_slice_uninit(len(data))
        ctypes.memmove(s.payload_ptr, data, len(data))
        s.assume_init().send()

    def publish_weights(self, version, flat):
        s = self.weights_pub.loan_slice_uninit(self.num_params)
        np.ctypeslib.as_array((ctypes.c_float * self.num_params).from_address(s.payload_ptr))[:] = flat
        h = s.user_header().contents
        h.protocol_version, h.version, h.num_params = PROTOCOL_VERSION, version, self.num_params
        h.learner_start_unix_ms = self.stamp
        s.assume_init().send()
        self.wake.notify()

    def republish(self):
        self.spec_pub.update_connections()
        self.weights_pub.update_connections()
        self.control_pub.update_connections()

    def drain_rollouts(self):
        n = 0
        while True:
            s = self.rollouts.receive()
            if s is None:
                return n
            s.delete()
            n += 1

    def stop(self, reason=1):
        self.control_pub.send_copy(ControlMessage(PROTOCOL_VERSION, COMMAND_STOP, self.stamp, reason, 0))
        self.wake.notify()

    def close(self):
        for p in (self.rollouts, self.spec_pub, self.weights_pub, self.control_pub):
            p.delete()
        self.wake.close()
        self.__dict__.clear()
