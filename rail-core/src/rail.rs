//! The RAIL controller: one [`Rail::step`] runs a whole control tick.

use crate::action::{sat1, Action};
use crate::audit::{AuditRecord, Flags};
use crate::authority::{rate_limit, Ema};
use crate::bandit::BanditConfig;
use crate::config::{ConfigError, RailConfig};
use crate::cue::ood::OodModel;
use crate::inputs::{CueInputs, StepInput};
use crate::irs::noisy_or;
use crate::rng::Pcg32;
use crate::shield::{ShieldContext, ShieldSet, StandardShields};
use core::mem::MaybeUninit;

use crate::state::StateError;
pub use crate::state::{Pending, RailState, DEFAULT_RING};

/// What one [`Rail::step`] returns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput<const K: usize = 9> {
    /// The action to execute, finite and inside `[-1, 1]^2`.
    pub executed: Action,
    /// The audit record of the tick.
    pub audit: AuditRecord<K>,
}

/// What one [`Rail::feedback`] did to the bandit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FeedbackReport {
    /// Decisions scored as successes (no takeover within the horizon).
    pub successes: u16,
    /// Decisions scored as failures (a takeover within the horizon).
    pub failures: u16,
}

/// A tick worked out by [`Rail::propose`] but not applied yet: everything
/// [`Rail::step`] computes except the human override. [`Rail::commit`] applies it.
///
/// It holds what the tick writes into the state (the new EMA, authority, the bandit
/// generator after its draw, the decision to remember) and the audit record of the tick
/// as it stands without a human, so it is small next to the controller: what a caller
/// keeps while the human decides, instead of a copy of the whole controller.
#[derive(Clone, Copy, Debug, PartialEq)]
#[must_use = "a proposal changes nothing until it is committed"]
pub struct Proposal<const K: usize = 9> {
    /// The controller's generation it was made in (see [`Rail::commit`]).
    generation: u32,
    ema: Ema,
    rng: Pcg32,
    /// `|a~_t - a_t|` of the engaged decision (0 when none was).
    effort: f32,
    /// The blended action before the human override and the final saturation.
    blended: Action,
    /// The record without a human: `executed` is what runs if no human acts.
    audit: AuditRecord<K>,
}

impl<const K: usize> Proposal<K> {
    /// What is executed if no human acts on this tick.
    pub fn executed(&self) -> Action {
        self.audit.executed
    }

    /// The audit record the tick has if no human acts (a committed human action adds the
    /// `HUMAN_*` flags and replaces `executed`).
    pub fn audit(&self) -> &AuditRecord<K> {
        &self.audit
    }

    /// The tick this proposal is for (the state's tick plus one).
    pub fn tick(&self) -> u32 {
        self.audit.tick
    }
}

/// Why [`Rail::commit`] refused a proposal: the controller's state changed after the
/// proposal was made (another commit, a [`Rail::feedback`], a reset, a new episode, a
/// reconfiguration or a restored state), so applying it would write values computed
/// from a state that is gone. Nothing was changed; propose again.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StaleProposal {
    /// The tick the proposal was for.
    pub proposed_tick: u32,
    /// The controller's tick when it was refused.
    pub state_tick: u32,
}

impl core::fmt::Display for StaleProposal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "stale proposal for tick {}: the controller's state changed since (now at tick {})",
            self.proposed_tick, self.state_tick
        )
    }
}

/// The RAIL safety layer for an `N`-beam LiDAR, `K` arms over shield set `S`, and a
/// pending-decision ring of capacity `D`.
///
/// A tick is [`Rail::step`], or [`Rail::propose`] then [`Rail::commit`] when the
/// caller must see what would execute before a human decides; then
/// [`Rail::feedback`]. At the start of each episode of a closed loop call
/// [`Rail::begin_episode`]: it clears the episode's transients and keeps what the bandit
/// has learned. [`Rail::reset`] is a full restart (the bandit's prior and seed again).
///
/// ```
/// use rail_core::{Action, CueInputs, Rail, RailConfig, StepInput};
///
/// let mut rail: Rail = Rail::new(RailConfig::default()).unwrap();
/// let input = StepInput { cues: CueInputs::clear(10.0), action: Action::new(0.1, 0.2), human: None };
/// let out = rail.step(&input);
/// // A clear road is no risk: the policy's action runs untouched.
/// assert_eq!(out.executed, input.action);
/// assert_eq!(out.audit.alpha, 0.0);
/// rail.feedback(false);
/// ```
#[derive(Clone, Debug)]
pub struct Rail<const N: usize = 72, const K: usize = 9, S: ShieldSet = StandardShields, const D: usize = DEFAULT_RING>
{
    config: RailConfig<N, K>,
    shields: S,
    state: RailState<K, D>,
    /// Bumped by every change of `state` (and by every reconfiguration), so a proposal
    /// made before a change is recognised as stale. Not part of the state's data.
    generation: u32,
}

impl<const N: usize, const K: usize, const D: usize> Rail<N, K, StandardShields, D> {
    /// A controller with the standard shields and `config`, validated.
    #[inline(always)]
    pub fn new(config: RailConfig<N, K>) -> Result<Self, ConfigError> {
        let shields = StandardShields::default();
        shields.validate()?;
        Self::with_shields(config, shields)
    }
}

impl<const N: usize, const D: usize> Rail<N, 9, StandardShields, D> {
    /// The default controller (the paper's defaults, the standard shields, the
    /// isotropic OOD placeholder), written straight into `slot`: the way to build one on
    /// a microcontroller, where [`Rail::new`]'s by-value configuration is copied on the
    /// stack several times. Then [`Rail::reconfigure`] sets the real configuration in
    /// place, with [`OodModel::load`](crate::OodModel::load) or
    /// [`OodModel::load_with`](crate::OodModel::load_with) for the calibrated model.
    /// Built this way, the 72-beam controller needs a few KB of stack, where `Rail::new`
    /// moves the 21 KB configuration by value several times (`.ci/firmware.sh` measures
    /// both on a Cortex-M4F).
    ///
    /// Fails only if the ring capacity `D` is shorter than the default feedback horizon.
    ///
    /// ```
    /// use core::mem::MaybeUninit;
    /// use rail_core::Rail;
    ///
    /// // On an MCU: `cortex_m::singleton!(: MaybeUninit<Rail> = MaybeUninit::uninit())`.
    /// let mut slot = Box::new(MaybeUninit::<Rail>::uninit());
    /// let rail = Rail::default_in(&mut slot).unwrap();
    /// rail.reconfigure(|cfg| {
    ///     cfg.authority.tau = 0.25;
    ///     let mean = [0.7; 72];
    ///     cfg.ood.load_with(&mean, |w| {
    ///         for (i, row) in w.iter_mut().enumerate() {
    ///             row.fill(0.0);
    ///             row[i] = 5.0;
    ///         }
    ///     }, 8.5, 2.0)
    /// })
    /// .unwrap();
    /// assert_eq!(rail.config().authority.tau, 0.25);
    /// assert_eq!(rail.config().ood.whitening_at(3, 3), 5.0);
    /// ```
    #[inline(always)]
    pub fn default_in(slot: &mut MaybeUninit<Self>) -> Result<&mut Self, ConfigError> {
        // The only part of the defaults that depends on the type's parameters.
        let bandit = BanditConfig::standard();
        let shields = StandardShields::default();
        bandit.validate(shields.len(), D)?;
        // Zeros for the model first, so the value is written straight into the slot, then
        // the placeholder filled in place: no copy of the model on the stack.
        let rail = slot.write(Self {
            config: RailConfig::default_with_ood(OodModel::zeroed()),
            shields,
            state: RailState::fresh(&bandit),
            generation: 0,
        });
        rail.config.ood.set_placeholder();
        Ok(rail)
    }
}

impl<const N: usize, const K: usize, S: ShieldSet, const D: usize> Rail<N, K, S, D> {
    /// A controller over a custom shield set (validate the shields' own parameters
    /// yourself); the config is validated against the set's size and the ring capacity.
    #[inline(always)]
    pub fn with_shields(config: RailConfig<N, K>, shields: S) -> Result<Self, ConfigError> {
        config.validate(shields.len(), D)?;
        let state = RailState::fresh(&config.bandit);
        Ok(Self { config, shields, state, generation: 0 })
    }

    /// The validated configuration.
    pub fn config(&self) -> &RailConfig<N, K> {
        &self.config
    }

    /// The shield set.
    pub fn shields(&self) -> &S {
        &self.shields
    }

    /// The mutable state.
    pub fn state(&self) -> &RailState<K, D> {
        &self.state
    }

    /// Change the configuration in place: `edit` changes what it needs (for the OOD
    /// model use [`OodModel::load`](crate::OodModel::load) or
    /// [`OodModel::load_with`](crate::OodModel::load_with), which copy nothing of the
    /// model's size on the stack), then the whole configuration is validated as
    /// [`Rail::with_shields`] validates it, and the state starts afresh as after
    /// construction.
    ///
    /// If `edit` or the validation fails, every setting but the OOD model is restored and
    /// the state is kept. The OOD model is valid whatever `edit` did (it can only be
    /// changed through its own checked constructors), so it stays as `edit` left it.
    pub fn reconfigure(
        &mut self,
        edit: impl FnOnce(&mut RailConfig<N, K>) -> Result<(), ConfigError>,
    ) -> Result<(), ConfigError> {
        self.edit_validated(|config, _| edit(config))
    }

    /// [`Rail::reconfigure`] that may also change the shield set. As with
    /// [`Rail::with_shields`], the shields' own parameters are for `edit` to check (for
    /// the standard set, [`StandardShields::validate`]); on error the shields are
    /// restored too.
    pub fn reconfigure_with(
        &mut self,
        edit: impl FnOnce(&mut RailConfig<N, K>, &mut S) -> Result<(), ConfigError>,
    ) -> Result<(), ConfigError>
    where
        S: Clone,
    {
        let shields = self.shields.clone();
        let result = self.edit_validated(edit);
        if result.is_err() {
            self.shields = shields;
        }
        result
    }

    /// The body of both `reconfigure`s: edit, validate, then reset the state or restore
    /// the settings.
    fn edit_validated(
        &mut self,
        edit: impl FnOnce(&mut RailConfig<N, K>, &mut S) -> Result<(), ConfigError>,
    ) -> Result<(), ConfigError> {
        // Even a failed edit may have changed the OOD model a proposal was made with.
        self.generation = self.generation.wrapping_add(1);
        let c = &self.config;
        let saved = (c.weights, c.authority, c.ema_beta, c.alpha_rate, c.curvature, c.ttc, c.bandit);
        let result =
            edit(&mut self.config, &mut self.shields).and_then(|()| self.config.validate(self.shields.len(), D));
        match result {
            Ok(()) => self.reset(),
            Err(_) => {
                let c = &mut self.config;
                (c.weights, c.authority, c.ema_beta, c.alpha_rate, c.curvature, c.ttc, c.bandit) = saved;
            }
        }
        result
    }

    /// Back to the state right after construction (same seed, same prior): a full
    /// restart that forgets what the bandit learned. Between episodes of a closed loop
    /// call [`Rail::begin_episode`] instead.
    pub fn reset(&mut self) {
        self.state = RailState::fresh(&self.config.bandit);
        self.generation = self.generation.wrapping_add(1);
    }

    /// Start a new episode; the one way a closed loop (training, evaluation, the
    /// vehicle after a stop) should begin each episode.
    ///
    /// Clears the episode's transients: the smoothed IRS (the next tick primes it
    /// afresh), the authority (back to 0, ramping up at the rate limit), the takeover
    /// latch, and the pending decisions. Keeps what carries across episodes: the bandit's
    /// parameters, temperature, update count and generator, so it goes on learning, and
    /// the tick counter, so audit ticks stay unique over the controller's life.
    ///
    /// The pending decisions are dropped unscored, since their horizon reaches into an
    /// episode that has ended, and the number dropped is returned. A caller that knows
    /// how they ended scores them first: for example [`Rail::feedback`]`(true)` after a
    /// crash or a takeover at the end of the episode.
    pub fn begin_episode(&mut self) -> u16 {
        let st = &mut self.state;
        let dropped = u16::try_from(st.pending.len()).unwrap_or(u16::MAX);
        st.pending.clear();
        st.ema = Ema::new();
        st.alpha = 0.0;
        st.takeover = false;
        self.generation = self.generation.wrapping_add(1);
        dropped
    }

    /// Put a state back, for example a checkpoint's ([`RailState`] serialises with the
    /// feature `serde`): the controller then goes on exactly as the one the state was
    /// taken from, given the same configuration and shields.
    ///
    /// The state is checked against this controller's configuration first (the
    /// bandit's parameters within `theta_max`, its temperature within its range, arms
    /// below `K`, the pending decisions' values and order, the EMA and authority in
    /// range; see [`StateField`](crate::state::StateField)), and a state no controller
    /// with this configuration could be in is refused with the first field found wrong;
    /// the controller is then left as it was. Proposals made before are stale either way.
    ///
    /// ```
    /// use rail_core::{Action, CueInputs, Rail, RailConfig, StepInput};
    ///
    /// let mut rail: Rail = Rail::new(RailConfig::default()).unwrap();
    /// let input = StepInput { cues: CueInputs::clear(10.0), action: Action::new(0.1, 0.2), human: None };
    /// rail.step(&input);
    /// let saved = rail.state().clone();
    /// let mut resumed: Rail = Rail::new(RailConfig::default()).unwrap();
    /// resumed.restore_state(saved).unwrap();
    /// assert_eq!(resumed.step(&input), rail.step(&input));
    /// ```
    pub fn restore_state(&mut self, state: RailState<K, D>) -> Result<(), StateError> {
        self.generation = self.generation.wrapping_add(1);
        state.check(&self.config.bandit)?;
        self.state = state;
        Ok(())
    }

    /// Run one control tick: [`Rail::propose`] then [`Rail::commit`] with the input's
    /// human action, in one call.
    ///
    /// Fault rules, in order:
    /// 1. each cue whose inputs are non-finite or out of range reads maximal risk
    ///    (`1.0`) and sets its `*_INPUT_FAULT` flag;
    /// 2. a policy action with a non-finite channel is flagged `ACTION_NON_FINITE`: a
    ///    shield is engaged regardless of `alpha`, applied to the neutral action, and its
    ///    output is executed (`u = a~`); a finite action outside `[-1, 1]^2` is saturated
    ///    and flagged `ACTION_OUT_OF_RANGE`;
    /// 3. a human action always wins (`HUMAN_OVERRIDE`); a non-finite human channel keeps
    ///    the controller's value for that channel (`HUMAN_NON_FINITE`), an out-of-range
    ///    one is saturated (`HUMAN_OUT_OF_RANGE`);
    /// 4. the executed action is always finite and inside `[-1, 1]^2`.
    pub fn step(&mut self, input: &StepInput<N>) -> StepOutput<K> {
        let proposal = self.work_out(&input.cues, input.action);
        // Fresh by construction: nothing ran between the two.
        self.apply(proposal, input.human)
    }

    /// The first half of a tick: everything [`Rail::step`] computes from the cues and
    /// the policy's action `action` (fault rules 1, 2 and 4), without changing the
    /// controller. [`Proposal::executed`] is what runs if no human acts; hand the
    /// proposal and the human's decision to [`Rail::commit`].
    ///
    /// ```
    /// use rail_core::{Action, CueInputs, Rail, RailConfig, StepInput};
    ///
    /// let mut rail: Rail = Rail::new(RailConfig::default()).unwrap();
    /// let mut twin = rail.clone();
    /// let cues = CueInputs::clear(10.0);
    /// let proposal = rail.propose(&cues, Action::new(0.1, 0.2));
    /// // The human sees `proposal.executed()` and decides to brake.
    /// let human = Some(Action::new(0.0, -1.0));
    /// let out = rail.commit(proposal, human).unwrap();
    /// assert_eq!(out, twin.step(&StepInput { cues, action: Action::new(0.1, 0.2), human }));
    /// // A proposal is for one state: once committed, it is stale.
    /// assert!(rail.commit(proposal, None).is_err());
    /// ```
    pub fn propose(&self, cues: &CueInputs<N>, action: Action) -> Proposal<K> {
        self.work_out(cues, action)
    }

    /// The body of [`Rail::propose`], inlined into [`Rail::step`] so the one-call tick
    /// keeps the proposal in registers rather than returning it through memory.
    #[inline(always)]
    fn work_out(&self, cues_in: &CueInputs<N>, action: Action) -> Proposal<K> {
        let cfg = &self.config;
        let st = &self.state;
        let tick = st.tick.wrapping_add(1);
        let mut flags = Flags::EMPTY;

        // Cues.
        let curv = cfg.curvature.evaluate(cues_in.kappa_plan, cues_in.yaw_rate, cues_in.speed);
        let ttc = cfg.ttc.evaluate(cues_in.threat.as_ref());
        let ood = cfg.ood.evaluate(&cues_in.ranges);
        flags.set_if(Flags::CURV_INPUT_FAULT, curv.fault);
        flags.set_if(Flags::TTC_INPUT_FAULT, ttc.fault);
        flags.set_if(Flags::OOD_INPUT_FAULT, ood.fault);
        // Every cue already returns a risk in [0, 1] (`CueReading::ok` or `FAULT`).
        let c = [curv.risk, ttc.risk, ood.risk];

        // IRS -> EMA -> authority -> rate limit.
        let irs = noisy_or(&cfg.weights, &c);
        let mut ema_next = st.ema;
        let ema = ema_next.update(irs.value, cfg.ema_beta);
        flags.set_if(Flags::ABOVE_THRESHOLD, ema > cfg.authority.tau);
        let target = cfg.authority.alpha(ema);
        let limited = rate_limit(st.alpha, target, cfg.alpha_rate);
        flags.set_if(Flags::RATE_LIMITED, limited != target);
        let alpha = crate::math::unit(limited, 1.0);

        // Policy action.
        let a_in = action;
        let a_finite = a_in.is_finite();
        flags.set_if(Flags::ACTION_NON_FINITE, !a_finite);
        flags.set_if(Flags::ACTION_OUT_OF_RANGE, a_finite && !a_in.is_valid());
        let a = if a_finite { a_in.saturate() } else { Action::ZERO };

        // Shield selection, only when it matters.
        // The scores go in the audit every tick; an engaged tick has them from the draw.
        let mut scores = [0.0f32; K];
        let mut rng = *st.bandit.rng();
        let engage = alpha > 0.0 || !a_finite;
        let (arm, arm_probability, a_shield) = if engage {
            let sel = st.bandit.select_with(&mut rng, &c, &mut scores);
            let ctx = ShieldContext::from_inputs(cues_in, cfg.curvature.speed_max);
            let a_tilde = self.apply_arm(sel.arm, a, &ctx);
            (Some(sel.arm), sel.probability, a_tilde)
        } else {
            scores = st.bandit.scores(&c);
            (None, 0.0, a)
        };
        flags.set_if(Flags::SHIELD_ACTIVE, arm.is_some());
        let effort = if arm.is_some() { a_shield.distance(&a) } else { 0.0 };
        // The decision goes into a full ring at commit: the oldest one will be dropped.
        flags.set_if(Flags::FEEDBACK_OVERFLOW, arm.is_some() && st.pending.is_full());

        // Blend. alpha = 0 returns `a` itself: bit-for-bit minimal interference.
        let base = if a_finite { a } else { a_shield };
        let blended = if alpha == 0.0 {
            base
        } else {
            Action::new(blend(base.steer, a_shield.steer, alpha), blend(base.accel, a_shield.accel, alpha))
        };

        let audit = AuditRecord {
            tick,
            cues: c,
            irs: irs.value,
            irs_ema: ema,
            dominant: irs.dominant,
            alpha,
            arm,
            arm_probability,
            scores,
            action: a_in,
            shield_action: a_shield,
            executed: blended.saturate(),
            flags,
        };
        Proposal { generation: self.generation, ema: ema_next, rng, effort, blended, audit }
    }

    /// The second half of a tick: apply `human`'s decision to `proposal` (fault rule 3:
    /// a human action always wins, channel by channel) and write the tick into the
    /// state. [`Rail::propose`] then `commit` gives exactly what [`Rail::step`] gives.
    ///
    /// A proposal is valid for the state it was made from only. If the state changed
    /// since (another commit, [`Rail::feedback`], [`Rail::reset`],
    /// [`Rail::begin_episode`], a reconfiguration or a restored state), the proposal is
    /// refused with [`StaleProposal`] and the controller is left unchanged: propose
    /// again. So is a proposal whose tick does not follow the controller's, such as
    /// one made by another controller; one made by an identical copy of this
    /// controller (a clone in the same state) is accepted, as it is the same tick.
    pub fn commit(&mut self, proposal: Proposal<K>, human: Option<Action>) -> Result<StepOutput<K>, StaleProposal> {
        let next = self.state.tick.wrapping_add(1);
        if proposal.generation != self.generation || proposal.audit.tick != next {
            return Err(StaleProposal { proposed_tick: proposal.audit.tick, state_tick: self.state.tick });
        }
        Ok(self.apply(proposal, human))
    }

    /// [`Rail::commit`] of a proposal known to be fresh.
    #[inline(always)]
    fn apply(&mut self, proposal: Proposal<K>, human: Option<Action>) -> StepOutput<K> {
        let Proposal { ema, rng, effort, blended, mut audit, .. } = proposal;
        let st = &mut self.state;

        // Human override.
        if let Some(h) = human {
            let flags = &mut audit.flags;
            flags.insert(Flags::HUMAN_OVERRIDE);
            flags.set_if(Flags::HUMAN_NON_FINITE, !h.is_finite());
            flags.set_if(Flags::HUMAN_OUT_OF_RANGE, h.is_finite() && !h.is_valid());
            let pick = |x: f32, fallback: f32| if x.is_finite() { sat1(x) } else { fallback };
            audit.executed = Action::new(pick(h.steer, blended.steer), pick(h.accel, blended.accel)).saturate();
            // Delayed feedback: a takeover fails every pending decision.
            st.takeover = true;
        }

        st.tick = audit.tick;
        st.ema = ema;
        st.alpha = audit.alpha;
        st.bandit.set_rng(rng);
        if let Some(k) = audit.arm {
            let p = Pending { tick: audit.tick, arm: k, context: audit.cues, effort };
            if let Err(p) = st.pending.push_back(p) {
                // Full: the oldest decision can no longer be scored honestly; drop it
                // (the proposal flagged `FEEDBACK_OVERFLOW`) rather than invent an outcome.
                let _ = st.pending.pop_front();
                let _ = st.pending.push_back(p);
            }
        }
        self.generation = self.generation.wrapping_add(1);
        StepOutput { executed: audit.executed, audit }
    }

    /// Close the tick for the bandit: call once after every [`Rail::step`], with
    /// `takeover = true` if a human took over on this tick (a human action passed to
    /// `step` counts as well).
    ///
    /// A takeover scores every pending decision as a failure (feedback
    /// `0 - lambda effort`); decisions that have waited `Delta` ticks without a takeover
    /// score as successes (`1 - lambda effort`). Only the chosen arm of each decision
    /// moves. Bounded work: at most `D` decisions per call.
    pub fn feedback(&mut self, takeover: bool) -> FeedbackReport {
        let cfg = &self.config.bandit;
        let st = &mut self.state;
        self.generation = self.generation.wrapping_add(1);
        let failed = takeover || st.takeover;
        st.takeover = false;
        let mut report = FeedbackReport::default();
        let horizon = u32::from(cfg.horizon);
        while let Some(p) = st.pending.front().copied() {
            let age = st.tick.wrapping_sub(p.tick);
            let success = if failed {
                false
            } else if age >= horizon {
                true
            } else {
                break;
            };
            let _ = st.pending.pop_front();
            let f = if success { 1.0 } else { 0.0 } - cfg.effort_penalty * p.effort;
            st.bandit.update(cfg, p.arm, &p.context, f);
            if success {
                report.successes = report.successes.saturating_add(1);
            } else {
                report.failures = report.failures.saturating_add(1);
            }
        }
        report
    }

    fn apply_arm(&self, k: u8, a: Action, ctx: &ShieldContext) -> Action {
        let Some(arm) = self.config.bandit.arms.get(usize::from(k)) else {
            return a;
        };
        let idx = usize::from(arm.shield);
        let proposal = self.shields.apply(idx, a, ctx, arm.gain);
        // Locality, enforced: only the shield's own channel may change.
        match self.shields.channel(idx) {
            Some(ch) => a.with(ch, sat1(proposal.get(ch))),
            None => a,
        }
    }
}

/// `(1 - alpha) a + alpha b`, kept inside `[min(a, b), max(a, b)]` despite rounding.
#[inline]
fn blend(a: f32, b: f32, alpha: f32) -> f32 {
    let x = (1.0 - alpha) * a + alpha * b;
    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
    crate::math::clamp_nan_lo(x, lo, hi)
}
