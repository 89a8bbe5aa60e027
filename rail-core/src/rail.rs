//! The RAIL controller: one [`Rail::step`] runs a whole control tick.

use crate::action::{sat1, Action};
use crate::audit::{AuditRecord, Flags};
use crate::authority::{rate_limit, Ema};
use crate::bandit::{BanditConfig, BanditState};
use crate::config::{ConfigError, RailConfig};
use crate::cue::ood::OodModel;
use crate::inputs::StepInput;
use crate::irs::noisy_or;
use crate::shield::{ShieldContext, ShieldSet, StandardShields};
use core::mem::MaybeUninit;
use heapless::Deque;

/// Default capacity of the pending-decision ring (bounds the feedback horizon).
pub const DEFAULT_RING: usize = 64;

/// One engaged decision waiting for its delayed feedback.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Pending {
    /// Tick the decision was taken at.
    pub tick: u32,
    /// The arm chosen.
    pub arm: u8,
    /// The context `c_t` it was chosen in.
    pub context: [f32; 3],
    /// Effort `|a~_t - a_t|`.
    pub effort: f32,
}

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

/// The controller's mutable state, separate from its validated configuration.
#[derive(Clone, Debug)]
pub struct RailState<const K: usize = 9, const D: usize = DEFAULT_RING> {
    tick: u32,
    ema: Ema,
    alpha: f32,
    bandit: BanditState<K>,
    pending: Deque<Pending, D>,
    takeover: bool,
}

impl<const K: usize, const D: usize> RailState<K, D> {
    /// The state right after construction: no ticks, no authority, the bandit's prior.
    fn fresh(bandit: &BanditConfig<K>) -> Self {
        Self {
            tick: 0,
            ema: Ema::new(),
            alpha: 0.0,
            bandit: BanditState::new(bandit),
            pending: Deque::new(),
            takeover: false,
        }
    }

    /// Ticks run so far.
    pub fn tick(&self) -> u32 {
        self.tick
    }
    /// Current smoothed IRS.
    pub fn irs_ema(&self) -> f32 {
        self.ema.value()
    }
    /// Authority of the last tick.
    pub fn alpha(&self) -> f32 {
        self.alpha
    }
    /// The bandit.
    pub fn bandit(&self) -> &BanditState<K> {
        &self.bandit
    }
    /// Decisions still waiting for feedback, oldest first.
    pub fn pending(&self) -> impl Iterator<Item = &Pending> {
        self.pending.iter()
    }
}

/// The RAIL safety layer for an `N`-beam LiDAR, `K` arms over shield set `S`, and a
/// pending-decision ring of capacity `D`.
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
        Ok(Self { config, shields, state })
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

    /// Back to the state right after construction (same seed, same prior).
    pub fn reset(&mut self) {
        self.state = RailState::fresh(&self.config.bandit);
    }

    /// Run one control tick.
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
        let cfg = &self.config;
        let st = &mut self.state;
        st.tick = st.tick.wrapping_add(1);
        let mut flags = Flags::EMPTY;
        let cues_in = &input.cues;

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
        let ema = st.ema.update(irs.value, cfg.ema_beta);
        flags.set_if(Flags::ABOVE_THRESHOLD, ema > cfg.authority.tau);
        let target = cfg.authority.alpha(ema);
        let limited = rate_limit(st.alpha, target, cfg.alpha_rate);
        flags.set_if(Flags::RATE_LIMITED, limited != target);
        let alpha = crate::math::unit(limited, 1.0);
        st.alpha = alpha;

        // Policy action.
        let a_in = input.action;
        let a_finite = a_in.is_finite();
        flags.set_if(Flags::ACTION_NON_FINITE, !a_finite);
        flags.set_if(Flags::ACTION_OUT_OF_RANGE, a_finite && !a_in.is_valid());
        let a = if a_finite { a_in.saturate() } else { Action::ZERO };

        // Shield selection, only when it matters.
        // The scores go in the audit every tick; an engaged tick has them from the draw.
        let mut scores = [0.0f32; K];
        let engage = alpha > 0.0 || !a_finite;
        let (arm, arm_probability, a_shield) = if engage {
            let sel = st.bandit.select(&c, &mut scores);
            let ctx = ShieldContext::from_inputs(cues_in, cfg.curvature.speed_max);
            let a_tilde = self.apply_arm(sel.arm, a, &ctx);
            (Some(sel.arm), sel.probability, a_tilde)
        } else {
            scores = st.bandit.scores(&c);
            (None, 0.0, a)
        };
        flags.set_if(Flags::SHIELD_ACTIVE, arm.is_some());

        // Blend. alpha = 0 returns `a` itself: bit-for-bit minimal interference.
        let base = if a_finite { a } else { a_shield };
        let mut u = if alpha == 0.0 {
            base
        } else {
            Action::new(blend(base.steer, a_shield.steer, alpha), blend(base.accel, a_shield.accel, alpha))
        };

        // Human override.
        let mut takeover = false;
        if let Some(h) = input.human {
            takeover = true;
            flags.insert(Flags::HUMAN_OVERRIDE);
            flags.set_if(Flags::HUMAN_NON_FINITE, !h.is_finite());
            flags.set_if(Flags::HUMAN_OUT_OF_RANGE, h.is_finite() && !h.is_valid());
            let pick = |x: f32, fallback: f32| if x.is_finite() { sat1(x) } else { fallback };
            u = Action::new(pick(h.steer, u.steer), pick(h.accel, u.accel));
        }
        let executed = u.saturate();

        // Delayed feedback bookkeeping: a takeover fails every pending decision.
        let st = &mut self.state;
        if takeover {
            st.takeover = true;
        }
        if let Some(k) = arm {
            let p = Pending { tick: st.tick, arm: k, context: c, effort: a_shield.distance(&a) };
            if let Err(p) = st.pending.push_back(p) {
                // Full: the oldest decision can no longer be scored honestly; drop it
                // and say so rather than inventing an outcome.
                let _ = st.pending.pop_front();
                let _ = st.pending.push_back(p);
                flags.insert(Flags::FEEDBACK_OVERFLOW);
            }
        }

        let audit = AuditRecord {
            tick: st.tick,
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
            executed,
            flags,
        };
        StepOutput { executed, audit }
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
