# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The gain server node: one GainSchedule, published latched on ``gain_schedule``.

A managed (lifecycle) node, as ros2_control's controllers and nav2's servers are:
*configure* reads the parameters, loads (or synthesizes) the schedule and checks it
against its proof; *activate* publishes it, latched; *deactivate* withdraws it (a reader
that joins while the server is inactive gets none; agents that hold it keep it);
*cleanup* forgets it.  With ``autostart`` (the default) the node configures and activates
itself, so ``ros2 run gain_server gain_server`` serves at once; ``-p autostart:=false``
leaves it unconfigured for a lifecycle manager (``ros2 lifecycle set`` or the
``change_state`` service).
"""

from __future__ import annotations

import array
import sys
import time

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn

from lpv_core.errors import LPVError
from lpv_core.gains import load_schedule
from lpv_core.integrity import load_key
from lpv_core.limits import DEFAULT_LIMITS
from lpv_core.progress import forwarded
from lpv_core.scenario import load_scenario
from lpv_core.wire import MODES, schedule_to_wire
from lpv_msgs.msg import AgentGains, GainSchedule
from lpv_ros import spin
from lpv_ros.node_base import AUTOSTART, ManagedNode
from lpv_ros.node_help import help_requested
from lpv_ros.params import Param, help_text
from lpv_ros.qos import profile
from lpv_ros.topics import GAIN_SCHEDULE, SCHEDULE_QOS

__all__ = ["GainServer", "PARAMETERS", "schedule_message", "main"]


def _float_array(values) -> array.array:
    return array.array("d", [float(v) for v in values])


def schedule_message(fields: dict) -> GainSchedule:
    """Build a GainSchedule from the fields of :func:`lpv_core.wire.schedule_to_wire`.

    Parameters
    ----------
    fields : dict
        Every GainSchedule field except ``stamp``.

    Returns
    -------
    GainSchedule
        The message, stamp left at zero.
    """
    msg = GainSchedule()
    msg.scenario = fields["scenario"]
    msg.scenario_hash = fields["scenario_hash"]
    msg.n = int(fields["n"])
    msg.p = int(fields["p"])
    msg.num_followers = int(fields["num_followers"])
    msg.rho_min = float(fields["rho_min"])
    msg.rho_max = float(fields["rho_max"])
    msg.design_points = _float_array(fields["design_points"])
    msg.corner_points = _float_array(fields["corner_points"])
    msg.mode = fields["mode"]
    msg.rho_dot_max = float(fields["rho_dot_max"])
    msg.performance_bound = float(fields["performance_bound"])
    msg.table_rel_error = float(fields["table_rel_error"])
    msg.digest = fields["digest"]
    msg.signature = fields["signature"]
    msg.proof = fields.get("proof", "")
    agents = []
    for a in fields["agents"]:
        entry = AgentGains()
        entry.id = int(a["id"])
        entry.neighbors = array.array("I", [int(j) for j in a["neighbors"]])
        entry.pinned = bool(a["pinned"])
        entry.vartheta = float(a["vartheta"])
        entry.rho_grid = _float_array(a["rho_grid"])
        entry.gains = _float_array(a["gains"])
        agents.append(entry)
    msg.agents = agents
    return msg


#: The node's ROS parameters (read-only), declared, printed by --help and installed as
#: config/gain_server.yaml from this one table.
PARAMETERS = (
    Param("schedule_file", "", "schedule.json to publish; empty: synthesize `scenario`"),
    Param("scenario", "", "scenario name or YAML path (the schedule's hash and proof are "
                          "checked against it)"),
    Param("mode", "interpolated", "gain tables to publish", choices=MODES),
    Param("expected_hash", "", "if set, the scenario hash the schedule must carry"),
    Param("executor", spin.DEFAULT_EXECUTOR, "the executor", choices=spin.EXECUTORS),
    Param("key_file", "", "if set, the shared key: the schedule file must be signed with it"),
    Param("limits", "", "input limits other than the defaults, NAME=VALUE comma-separated "
                        "(e.g. max_schedule_bytes=600000000)"),
    Param("allow_unproven_gains", False, "publish a schedule whose proof cannot be checked "
                                         "(no proof or no scenario in it): gives up the check "
                                         "that the gains are what Theorem 1 proves"),
    AUTOSTART,
)
#: What a user adds after the installed parameter file (the README's line).
CONFIG_EXAMPLE = "-p schedule_file:=out/paper/schedule.json"


class GainServer(ManagedNode):
    """Load or synthesize a scenario's gain schedule and publish it once, latched.

    ROS parameters (:data:`PARAMETERS`, read-only after start):

    ``schedule_file`` (str, '')
        ``schedule.json`` written by ``lpv synth``; empty: synthesize ``scenario``.
    ``scenario`` (str, '')
        Scenario name or YAML path.  With a schedule file, its content hash must equal
        the schedule's ``scenario_hash``.  Whether given or not, the gains must be what
        the schedule's proof gives for its scenario (this one, else the one the schedule
        carries; :func:`lpv_core.proof.verify_schedule`: Theorem 1's LMIs at every design
        point, the tables, the graph, Gamma, Theorem 2's figures; eigenvalues only).
    ``mode`` (str, 'interpolated')
        ``interpolated`` (Lemma 1) or ``switching``: which tables go on the wire.
    ``expected_hash`` (str, '')
        If set, the schedule's scenario hash must equal it.
    ``key_file`` (str, '')
        If set, the shared key (``lpv synth --key``): the schedule must be signed with it.
    ``limits`` (str, '')
        Input limits other than the defaults, ``NAME=VALUE`` comma-separated (e.g.
        ``max_schedule_bytes=600000000,max_followers=5000``; :mod:`lpv_core.limits`).
    ``allow_unproven_gains`` (bool, False)
        Publish a schedule whose proof cannot be checked (an older file with no proof or
        no scenario), logged as a warning.  A proof that is there and fails is refused
        whatever this says.
    ``autostart`` (bool, True)
        Configure and activate in the constructor; false: unconfigured until managed.

    The constructor takes the node's name and passes every other keyword argument
    (``context``, ``parameter_overrides``, ...) to :class:`rclpy.node.Node`.

    Notes
    -----
    Any failed check is logged as one error line naming what differs; *configure* then
    fails (the node stays unconfigured and publishes nothing) and :attr:`error` holds the
    message.  A parameter of the wrong type or out of range is that line at start.
    """

    PARAMETERS = PARAMETERS
    REFUSAL = "not publishing a gain schedule"

    def __init__(self, node_name: str = "gain_server", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        #: The executor ``run_node`` spins the node with.
        self.executor_kind = (self.params or {}).get("executor", spin.DEFAULT_EXECUTOR)
        #: Whether the published gains were checked against their proof.
        self.proof_checked = False
        #: The published message (None until published).
        self.schedule_msg: GainSchedule | None = None
        #: The latched writer while active (None otherwise).
        self.publisher = None
        self._fields: dict | None = None  # the checked wire fields, once configured
        self.autostart()

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        """Read the parameters, load (or synthesize) the schedule, check its proof."""
        p = self.params
        (self.schedule_file, self.scenario, self.mode, self.expected_hash, self.key_file,
         self.limits_text, self.allow_unproven) = (
            p["schedule_file"], p["scenario"], p["mode"], p["expected_hash"], p["key_file"],
            p["limits"], p["allow_unproven_gains"])
        self._fields = self._prepare()

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Publish the checked schedule, latched."""
        self.publisher = self.create_publisher(GainSchedule, GAIN_SCHEDULE,
                                               profile(SCHEDULE_QOS))
        self._publish(self._fields)
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Withdraw the schedule: a reader that joins now gets none (holders keep theirs)."""
        self._withdraw()
        self.get_logger().info("inactive: the gain schedule is withdrawn")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Forget the schedule (a new *configure* reads the file again)."""
        self._withdraw()
        self._fields, self.schedule_msg, self.proof_checked = None, None, False
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the writer."""
        self._withdraw()
        return super().on_shutdown(state)

    def _withdraw(self) -> None:
        if self.publisher is not None:
            self.destroy_publisher(self.publisher)
            self.publisher = None

    def _prepare(self) -> dict:
        """Load or synthesize the schedule, run every check, return the wire fields."""
        if not self.schedule_file and not self.scenario:
            raise LPVError("set parameter schedule_file (a schedule.json) or scenario "
                           "(a scenario to synthesize)")
        log = self.get_logger()
        limits = DEFAULT_LIMITS.with_overrides(self.limits_text)
        scenario_hash = None
        if self.scenario:
            sc = load_scenario(self.scenario, limits=limits)
            scenario_hash = sc.content_hash()
        key = load_key(self.key_file) if self.key_file else None
        if self.schedule_file:
            # refuses a file whose content does not match its digests (or, with a key, its
            # signatures): an edited gain, a NaN, a changed neighbour or a missing agent
            schedule = load_schedule(self.schedule_file, key=key, limits=limits)
            log.info(f"loaded {self.schedule_file} (scenario '{schedule.scenario}')")
            if scenario_hash is not None and scenario_hash != schedule.scenario_hash:
                raise LPVError(
                    f"schedule file {self.schedule_file} was computed for scenario hash "
                    f"{schedule.scenario_hash}, but scenario '{self.scenario}' has hash "
                    f"{scenario_hash}")
            raw = schedule.raw
            self._check_proof(raw, sc if self.scenario else None, limits)
        else:
            # Imported here: the design stack (scipy, the conic solver) is only needed when
            # the server synthesizes.
            from lpv_core.design import synthesize
            from lpv_core.gains import schedule_dict

            log.info(f"synthesizing the gain schedule of scenario '{sc.name}' "
                     f"(N = {sc.N}, hash {scenario_hash[:12]})")
            t0 = time.perf_counter()
            with forwarded(lambda text: log.info(f"synthesis: {text}")):
                design = synthesize(sc)
            raw = schedule_dict(design, key=key)
            self.proof_checked = True  # solved and verified here, in float64
            log.info(f"synthesis done in {time.perf_counter() - t0:.2f} s")
        if self.expected_hash and self.expected_hash != raw["scenario_hash"]:
            raise LPVError(f"the schedule's scenario hash {raw['scenario_hash']} does not "
                           f"match expected_hash {self.expected_hash}")
        return schedule_to_wire(raw, self.mode)

    def _check_proof(self, raw: dict, sc, limits) -> None:
        """The proof decides whether the gains are right, on every path (lpv_core.proof)."""
        from lpv_core.proof import ProofUnavailable, verify_schedule

        log = self.get_logger()
        try:
            checked = verify_schedule(raw, self.schedule_file, scenario=sc, limits=limits)
        except ProofUnavailable as exc:
            if not self.allow_unproven:
                raise LPVError(f"{exc}: refusing to publish gains whose proof cannot be "
                               "checked (synthesize again with `lpv synth`, or set "
                               "allow_unproven_gains:=true to publish them unchecked)") from None
            log.warning(f"{exc}: publishing it with the proof NOT checked "
                        "(allow_unproven_gains is true)")
            return
        bound = checked["bound"]  # None: the design has no Theorem 2 guarantee
        self.proof_checked = True
        log.info(f"gains proved against scenario '{checked['scenario']}' (hash "
                 f"{checked['scenario_hash'][:12]}{'' if sc is not None else ', carried'}) in "
                 f"{checked['seconds']:.2f} s (max eig Pi {checked['max_eig_pi']:.2e}, "
                 f"bound {'none' if bound is None else format(bound, '.6g')})")

    def _publish(self, fields: dict) -> None:
        msg = schedule_message(fields)
        msg.stamp = self.get_clock().now().to_msg()
        self.publisher.publish(msg)
        self.schedule_msg = msg
        self.get_logger().info(
            f"published the gain schedule of scenario '{msg.scenario}' "
            f"(hash {msg.scenario_hash[:12]}, digest {msg.digest[:12]}"
            f"{', signed' if msg.signature else ''}, "
            f"{'proof checked' if self.proof_checked else 'proof NOT checked'}, "
            f"{len(msg.agents)} agents, mode {msg.mode}, "
            f"table error {msg.table_rel_error:.2e}) on {self.publisher.topic_name}, latched")


def main(args: list[str] | None = None) -> int:
    """Run the gain server until SIGINT/SIGTERM; exit status 1 if it could not publish."""
    argv = sys.argv[1:] if args is None else args
    if help_requested(argv):
        print(help_text("ros2 run gain_server gain_server", PARAMETERS,
                        "Publishes the gain schedule K_i(rho) once, latched."))
        return 0
    stopper = spin.init(args)
    node = GainServer()
    if node.error is not None:
        spin.shutdown(None, [node])
        return 1
    spin.run_node(stopper, node)
    return 0


if __name__ == "__main__":
    sys.exit(main())
