"""The evaluation protocol of a study (torch-free, so the commands check a preset's in seconds): which episodes each
rung of a trial plays, and every setting that changes the scores, each with what it accepts
(:func:`evo_opt.common.typed.setting`). Built from a preset's ``study.protocol`` by ``validated(Protocol, node)``.

The paper's: quick = 20 episodes on fixed seeds, used as fitness; formal = 50 episodes on independent seeds
(early-stopping verification and q_base); final = 3 seed groups x 50 episodes on the task's test seeds."""

from __future__ import annotations

from dataclasses import dataclass

from evo_opt.common.typed import MAX_EPISODES, at_least, one_of, optional, setting

EPISODES = f"a positive integer up to {MAX_EPISODES}"
SEED = "an integer >= 0"


@dataclass(frozen=True)
class Protocol:
    quick_episodes: int = setting(20, EPISODES, at_least(1, MAX_EPISODES))
    quick_seed_start: int = setting(300000, SEED, at_least(0))
    formal_episodes: int = setting(50, EPISODES, at_least(1, MAX_EPISODES))
    formal_seed_start: int = setting(200000, SEED, at_least(0))
    final_groups: int = setting(3, EPISODES, at_least(1, MAX_EPISODES))
    final_episodes: int = setting(50, EPISODES, at_least(1, MAX_EPISODES))
    noise_seed: int = setting(0, SEED, at_least(0))
    # the formal evaluation (q_base, verifications) in this many chunks of formal_episodes / formal_chunks
    # consecutive seeds, chunk c with noise seed noise_seed + c, each kept in the study as it ends, so an
    # interrupted one goes on at its next chunk; 1 (the default): one noise stream, no chunk kept
    formal_chunks: int = setting(1, "a positive integer that divides formal_episodes", at_least(1))
    # env worker processes per evaluation (0: in process); part of the protocol since the
    # policy's noise batches, hence the scores, depend on it
    env_workers: int = setting(0, SEED, at_least(0))
    # envs in lockstep (None: the task's default_batch_size, else one per episode); also part of
    # the protocol, for the same reason
    batch_size: int | None = setting(None, "a positive integer or null", optional(at_least(1)))
    # honest selection: a quick score that reaches q_base, or the best of a search that accepted nothing, is
    # first confirmed on this many fresh episodes (seeds from confirm_seed_start) and judged by the mean of
    # its quick and confirmation episodes; the best is chosen among the top confirm_top quick scores so
    # confirmed. 0: the paper's rule (the quick score alone)
    confirm_episodes: int = setting(0, SEED, at_least(0))
    confirm_seed_start: int = setting(600000, SEED, at_least(0))
    confirm_top: int = setting(3, "a positive integer", at_least(1))
    # end every episode after this many steps (None: the task's benchmark limit, e.g. Push-T's 300); shorter
    # episodes score lower, so part of the protocol (its upper bound is the task's: sim.env_groups.check_episode_steps)
    max_episode_steps: int | None = setting(None, "null or a positive integer", optional(at_least(1)))
    # the diffusion noise: "batch" (the paper's: one stream per evaluation) or "episode" (each episode's from its
    # own seed, so a schedule and full precision play the same episodes: acceptance=paired)
    noise: str = setting("batch", "batch or episode", one_of("batch", "episode"))

    def related_checks(self):
        """The checks of one setting against another (run by ``validated`` after each field's own)."""
        yield ("formal_chunks", self.formal_chunks, f"a positive integer that divides formal_episodes ({self.formal_episodes})",
               self.formal_episodes % self.formal_chunks == 0)
