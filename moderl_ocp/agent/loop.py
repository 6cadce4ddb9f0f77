"""The ModeRL loop (paper Algorithm 1) with crash-safe checkpoints and per-episode metrics.

Each episode i: train the dynamics on D_{0:i} (continuing from the last parameters) →
snapshot it → solve the strategy's problem from s0, warm-started from the last plan →
execute the plan in the environment (open loop, or with MPC) → append the transitions →
checkpoint everything and append one line to ``metrics.jsonl``.

The run directory's layout is in :mod:`moderl_ocp.runfiles`; the loop writes it through
:mod:`moderl_ocp.agent.rundir_write`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from moderl_ocp.agent import decisions, rundir
from moderl_ocp.agent import rundir_write as write
from moderl_ocp.agent.episode import episode_metrics, execute_episode, probe_rules
from moderl_ocp.agent.guards import GuardedPolicy, hold_reason
from moderl_ocp.agent.hold import held_episode, start_hover
from moderl_ocp.agent.planning import Planner
from moderl_ocp.agent.retrain import restore_optimizer, retrain
from moderl_ocp.agent.risk import calibration_step, violation_states
from moderl_ocp.agent.rundir_write import to_jsonable
from moderl_ocp.agent.runstate import RunState as _State
from moderl_ocp.agent.runstate import note_agent_success, planning_marks, remember_marks
from moderl_ocp.agent.settings import AgentSettings
from moderl_ocp.agent.settings_file import resumed_settings
from moderl_ocp.agent.system import (
    CUSTOM_SCENARIO,
    build_system,
    check_resume_env,
    check_start,
    save_system,
    saved_spec,
    saved_task,
)
from moderl_ocp.envs import Transitions, collect_initial_dataset

log = logging.getLogger(__name__)


class ModeRLRun:
    """One ModeRL run in a directory; create with :meth:`start` or :meth:`resume`.

    The run acts in the env of ``settings.run.scenario`` (a shipped name or a scenario file), or
    in a user's ``env`` with a ``task`` (any Gymnasium env with Box spaces; ``info["mode"]``
    is optional and only used for evaluation; see :mod:`moderl_ocp.agent.system`).

    Args:
        settings: the run's settings.
        run_dir: its directory (created if missing).
        env: a user env (None: the scenario's own).
        task: the task in ``env`` (None: ``env.unwrapped.task``).
        spec: an already resolved scenario (resume reads the run's scenario.json).
    """

    def __init__(
        self, settings: AgentSettings, run_dir: str | Path, env=None, task=None, spec=None
    ) -> None:
        self.settings = settings
        self.run_dir = Path(run_dir)
        system = build_system(
            settings.run.scenario, decisions.probe_count(settings), env, task, spec
        )
        self.task = system.task  # the task (a quadcopter Scenario for shipped 2-D ones)
        self.spec = system.spec
        self.env = system.env
        if system.spec is None:  # a user task: the planner's checks, before any work
            from moderl_ocp.ocp.problem import OCPProblem

            OCPProblem.from_task(
                self.task, state_margin=settings.plan.state_margin,
                state_backoff=settings.plan.state_backoff,
            )  # fmt: skip
        self.model = None
        self.data: Transitions | None = None
        self.state: _State | None = None
        self.planner = Planner(self.task, settings)
        self._lock: rundir.RunLock | None = None  # held from start()/resume() until close()

    @property
    def scenario(self):
        """The old name of :attr:`task` (read-only)."""
        return self.task

    def close(self) -> None:
        """Release the run directory's lock (also released when the process exits)."""
        if self._lock is not None:
            self._lock.release()

    # --------------------------------------------------------------- set-up
    @classmethod
    def start(
        cls, settings: AgentSettings, run_dir: str | Path | None = None, *, env=None, task=None
    ) -> ModeRLRun:
        """A new run. Refuses a directory that already holds a checkpoint (use resume), a
        file, and a non-empty directory that is not a run directory; takes the run's lock
        (:mod:`moderl_ocp.agent.rundir`) and removes the directory again if the start fails.

        With ``env`` (and ``task``, unless the env has its own ``task``), the run acts in that
        env; ``settings.run.scenario`` is then recorded as ``"custom"``, the task is written to
        ``task.json``, and :meth:`resume` must be given the env again."""
        if env is not None and settings.run.scenario != CUSTOM_SCENARIO:
            settings = settings.replace(scenario=CUSTOM_SCENARIO)
        run_dir = Path(run_dir) if run_dir is not None else rundir.default_run_dir(settings)
        with rundir.claim_new_run_dir(run_dir) as lock:
            if rundir.verified_checkpoint(run_dir) is not None:
                raise ValueError(
                    f"run directory {run_dir} already holds a run; continue it with "
                    f"`moderl-ocp run --resume {run_dir}` or choose another --out"
                )
            run = cls(settings, run_dir, env=env, task=task)
            check_start(run.env, run.task, settings.run.seed)
            run._lock = lock
            write.write_settings(run.run_dir, settings.to_dict())
            save_system(run.run_dir, system=run._system())
            run.env.reset(seed=settings.run.seed)
            d0 = collect_initial_dataset(
                run.env,
                num_trajectories=settings.run.num_initial_trajectories,
                width=run.task.initial_width,
                seed=settings.run.seed,
                min_transitions=_min_d0(settings),
                task=run._user_task(),
            )
            run.data = d0
            write.write_d0(run.run_dir, d0, run.env.np_random.bit_generator.state)
            run.state = _State(
                completed_episodes=0,
                metrics=[],
                last_actions=None,
                env_rng=to_jsonable(run.env.np_random.bit_generator.state),
                consecutive_solved=0,
                desired_mode=run.task.desired_mode,
            )
        return run

    @classmethod
    def resume(
        cls, run_dir: str | Path, episodes: int | None = None, overrides: list[str] | None = None,
        *, env=None,
    ) -> ModeRLRun:  # fmt: skip
        """Continue a run from its last completed episode.

        Args:
            run_dir: the run directory.
            episodes: new total number of episodes (None keeps the run's).
            overrides: ``FIELD=VALUE`` changes to the saved settings (e.g.
                ``solved_consecutive=0`` to extend a run that stopped as solved).
            env: the user env of a run started with ``env=`` (``scenario = "custom"``),
                built as it was for the start (its noise RNG state is restored from the
                checkpoint); its task is read from the run's ``task.json``. Not accepted
                for a run on a shipped system or a scenario file (their world is in
                ``scenario.json``).
        """
        run_dir = Path(run_dir)
        settings_path = run_dir / rundir.SETTINGS_FILE
        lock = rundir.lock_existing_run(run_dir)  # every file below is verified when read
        saved, settings = resumed_settings(settings_path, overrides, episodes)
        ckpt = rundir.verified_checkpoint(run_dir)  # refuses an incomplete checkpoint
        rundir.check_resume(saved, settings, ckpt)
        custom = settings.run.scenario == CUSTOM_SCENARIO
        check_resume_env(run_dir, settings.run.scenario, env)
        task = saved_task(run_dir) if custom else None
        if custom and task is None:
            raise rundir.DamagedRunError(f"{run_dir} runs a user env but has no {rundir.TASK_FILE}")
        spec = None if custom else saved_spec(run_dir)  # None: an older run, by name
        run = cls(settings, run_dir, env=env, task=task, spec=spec)
        run._lock = lock
        if ckpt is None:
            # killed before the first episode finished: start over from D0 and its RNG state
            d0_path, rng_path = run_dir / rundir.D0_FILE, run_dir / rundir.D0_RNG_FILE
            if not d0_path.exists() or not rng_path.exists():
                raise FileNotFoundError(
                    f"{run_dir} has neither a checkpoint nor {d0_path.name}/{rng_path.name}"
                )
            run.data = rundir.read_transitions(d0_path)
            run.env.reset(seed=settings.run.seed)
            env_rng = rundir.read_json(rng_path)
            run.env.np_random.bit_generator.state = env_rng
            run.state = _State(0, [], None, env_rng, 0, run.task.desired_mode)
            if settings != saved:  # only once every file has been read and verified
                write.write_settings(run_dir, settings.to_dict())
            return run
        state_path = ckpt / rundir.STATE_FILE
        run.state = _State(**rundir.check_state(rundir.read_json(state_path), state_path))
        run.data = rundir.read_transitions(ckpt / rundir.DATA_FILE)
        run.model = rundir.load_model(ckpt / rundir.MODEL_DIR)
        restore_optimizer(run.model, ckpt, settings)
        run.env.reset(seed=settings.run.seed)
        run.env.np_random.bit_generator.state = run.state.env_rng
        if settings != saved:  # only once every file has been read and verified
            write.write_settings(run_dir, settings.to_dict())
        write.write_metrics(run_dir, run.state.metrics)  # drop an unfinished episode's line
        log.info("resumed %s after episode %d", run_dir, run.state.completed_episodes - 1)
        return run

    # ------------------------------------------------------------------ loop
    @property
    def finished(self) -> bool:
        s = self.state
        solved = (
            self.settings.run.solved_consecutive > 0
            and s.consecutive_solved >= self.settings.run.solved_consecutive
        )
        after = self.settings.run.stop_after_success
        exploited = (
            after is not None
            and s.first_success is not None
            and s.completed_episodes - 1 - s.first_success >= after
        )
        return s.completed_episodes >= self.settings.run.episodes or solved or exploited

    def run(self, callback=None) -> list[dict]:
        """Run episodes until the total is reached or the task is solved; returns all metrics.
        The run directory's lock is released when the run has finished."""
        while not self.finished:
            metrics = self.run_episode()
            if callback is not None:
                callback(metrics)
        self.close()
        return self.state.metrics

    def run_episode(self) -> dict:
        """Train, plan, execute, record and checkpoint one episode."""
        i = self.state.completed_episodes
        reached = any(m["reached_target"] for m in self.state.metrics)
        lv = decisions.episode_levels(
            self.settings, i, reached_before=reached, agent_succeeded=self.state.agent_succeeded,
            log_offset=self.state.risk_log_offset, horizon=self.task.horizon,
            inferred=sum(bool(m.get("inferred_violation")) for m in self.state.metrics),
            stalled=decisions.stalled_exploits(self.state.metrics),
        )  # fmt: skip
        repeat = decisions.repeats_success(self.settings, lv.exploit)
        repeat = repeat and self.state.agent_success_episode is not None
        reason = hold_reason(self.settings, self.state.metrics)
        if reason is not None and not repeat:  # a success of its own is repeated, else hold
            return self._held_episode(i, lv, reason, lost=False)
        train_time, train_status = self._train(i, reached)
        snap, warm_start = self._snapshot(i), self.state.last_actions
        if repeat:
            snap, warm_start, lv = self._success_plan_inputs(lv)
        guard = self.settings.guard.footing_guard
        self.planner.marks = planning_marks(self.state, self.settings.plan.violation_marks)
        t0 = time.perf_counter()
        plan = None
        if decisions.tries_exploit_first(self.settings, lv.exploit):  # exploit if it can
            lx = decisions.exploit_levels(self.settings, i, self.task.horizon)
            plan = self.planner.reachable_plan(snap, lx, warm_start)
            lv = lv if plan is None else lx
        knobs = {"beta": lv.beta, "delta": lv.delta, "risk_budget": lv.budget, "margin": lv.margin}
        if plan is None:
            both = decisions.plans_both_starts(self.settings, lv.exploit, repeat)
            plan = self.planner.plan(
                snap, warm_start=warm_start, both_starts=both, refuse_unsafe_start=guard, **knobs
            )
        solve_time = time.perf_counter() - t0
        if plan is None or (guard and not self.settings.plan.use_mpc and not plan.usable):
            why = "the retrained model puts the start outside the desired mode's level"
            if plan is not None:
                why = f"the open-loop plan is infeasible ({plan.result.status})"
            return self._held_episode(i, lv, why, lost=True, times=(train_time, train_status))
        policy = (
            self.planner.mpc_policy(snap, plan, **knobs) if self.settings.plan.use_mpc else None
        )
        if policy is not None and guard:
            policy = GuardedPolicy(policy, self._hover(), plan)
        probes = probe_rules(self.settings, self.model, self.task, lv.delta)
        executed = execute_episode(self.env, self.task, plan, policy, *probes)
        solve_time += executed["mpc_solve_time_s"]
        new = executed["transitions"]
        marked = violation_states(self.model, new)
        inferred = len(marked) > 0
        remember_marks(self.state, marked, self.task.start, self.settings.plan.violation_marks,
                       self.task.mode_axes)  # fmt: skip
        self.data = self.data.concatenate(new)
        metrics = episode_metrics(
            i, self.task, self.settings.run.solved_distance, plan, executed, lv.beta, lv.delta,
            train_time, train_status, solve_time, len(self.data),
        )  # fmt: skip
        metrics.update(
            inferred_violation=inferred, exploit=lv.exploit, mode_margin=lv.margin,
            risk_budget=None if lv.budget is None else float(lv.budget), held=False,
            lost_footing=bool(getattr(policy, "lost_footing", False)),
            fallback_steps=int(sum(getattr(policy, "fallbacks", []))), hold_reason=None,
            marks=0 if self.planner.marks is None else len(self.planner.marks),
        )  # fmt: skip
        r = plan.result
        write.write_episode(
            self.run_dir, i, actions=r.actions, pred_means=r.means, pred_covs=r.covariances,
            pred_mode_probs=r.mode_probs, states=executed["states"],
            executed_actions=executed["actions"], modes=executed["modes"], **executed["mpc"],
        )  # fmt: skip
        self._record(metrics, plan, inferred, lv.target_delta)
        return metrics

    def _hover(self):
        """State → the greedy step back to the start under the current model."""
        return start_hover(self.model, self.task)

    def _held_episode(
        self, i: int, lv: decisions.EpisodeLevels, reason: str, *, lost: bool,
        times: tuple[float, str] = (0.0, "skipped (held)"),
    ) -> dict:  # fmt: skip
        """An episode that holds at the start (:func:`~moderl_ocp.agent.hold.held_episode`)."""
        if not lost:  # the model of the last episode (trained once if there is none yet)
            if self.model is None:
                times = self._train(i, False)
            self._snapshot(i)  # every episode has its snapshot (figures, resume checks)
        metrics, plan, inferred = held_episode(self, i, lv, reason, lost=lost, times=times)
        self._record(metrics, plan, inferred, lv.target_delta)
        return metrics

    def _record(self, metrics: dict, plan, inferred: bool, target_delta: float) -> None:
        """Fold one finished episode into the run state and checkpoint it."""
        if plan.usable:
            self.state.last_actions = np.asarray(plan.result.actions).tolist()
        self.state.metrics.append(metrics)
        self.state.completed_episodes = metrics["episode"] + 1
        self.state.consecutive_solved = (
            self.state.consecutive_solved + 1 if metrics["success"] else 0
        )
        if metrics["success"] and self.state.first_success is None:
            self.state.first_success = metrics["episode"]
        note_agent_success(self.state, metrics, plan.result.actions, inferred)
        if self.settings.experimental.risk_calibration > 0:
            self.state.risk_log_offset += calibration_step(
                self.settings.experimental.risk_calibration, target_delta, inferred
            )
        self.state.env_rng = to_jsonable(self.env.np_random.bit_generator.state)
        self._checkpoint()

    # --------------------------------------------------------------- pieces
    def _system(self):
        from moderl_ocp.agent.system import RunSystem

        return RunSystem(self.env, self.task, self.spec)

    def _user_task(self):
        """The task to pass where an env's own task is not the plan's (a user env)."""
        return self.task if self.spec is None else None

    def _train(self, episode: int, reached: bool) -> tuple[float, str]:
        violated = any(m.get("inferred_violation", False) for m in self.state.metrics)
        self.model, seconds, status = retrain(
            self.model, self.data, self.settings, episode, self.run_dir,
            self.task.desired_mode, reached, violated, start=self.task.start,
        )  # fmt: skip
        return seconds, status

    def _snapshot(self, episode: int):
        from moderl_ocp.export import snapshot

        names = getattr(self.task, "state_names", None)
        meta = None
        if self.spec is None or self.spec.system != "quadcopter":  # name the state entries
            meta = {"state": [{"name": n, "unit": None} for n in names]} if names else None
        snap = snapshot(self.model, scenario=self.task, data=self.data, metadata=meta)
        write.write_snapshot(self.run_dir, episode, snap)
        return snap

    def _success_plan_inputs(self, lv: decisions.EpisodeLevels):
        """``exploit_model="success"``: the model snapshot, planned actions and levels (β,
        δ, margin, budget) of the episode :func:`note_agent_success` chose: its problem."""
        from moderl_ocp.runfiles import read_snapshot, snapshot_dir

        k = self.state.agent_success_episode
        m = self.state.metrics[k]
        lv = replace(
            lv, beta=float(m["beta"]), delta=float(m["delta"]),
            margin=float(m.get("mode_margin", lv.margin)), budget=m.get("risk_budget"),
        )  # fmt: skip
        snap = read_snapshot(snapshot_dir(self.run_dir, k))
        return snap, self.state.agent_success_actions, lv

    def _checkpoint(self) -> None:
        write.write_checkpoint(self.run_dir, self.data, self.model, self.state.to_dict())
        write.write_metrics(self.run_dir, self.state.metrics)


def _min_d0(settings: AgentSettings) -> int:
    """D0 must hold at least as many transitions as the largest inducing set."""
    return max(settings.model.num_inducing_experts, settings.model.num_inducing_gating)


read_metrics = rundir.read_metrics  # the documented name, kept here
