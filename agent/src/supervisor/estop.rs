//! E-Stop endpoints that fail safe (Spot's model): each registered endpoint must answer the
//! robot's challenge within its timeout. A silent endpoint settles the robot (abandon the
//! motion, leg to stance, hold); past its longer cut timeout the robot freezes and switches its
//! motors off. A check-in counts only if it answers the last challenge given to that endpoint,
//! so a replayed check-in does not keep a dead endpoint alive.

use legi_protocol::RequestError;

/// One registered endpoint.
#[derive(Debug, Clone, PartialEq)]
struct Endpoint {
    operator: String,
    name: String,
    timeout_s: f64,
    cut_timeout_s: f64,
    /// Robot clock, s, of the last counted check-in (or the registration).
    last_s: f64,
    /// The challenge its next check-in must answer.
    challenge: u64,
}

/// What the endpoints ask of the robot now.
#[derive(Debug, Clone, PartialEq)]
pub enum EstopDemand {
    /// Every endpoint is fresh (and enough are registered): motion may go on.
    Fresh,
    /// An endpoint is past its timeout, or fewer are registered than required: settle.
    Settle {
        /// Why, naming the endpoint.
        reason: String,
    },
    /// An endpoint is past its cut timeout: freeze and motors off.
    Cut {
        /// Why, naming the endpoint.
        reason: String,
    },
}

/// The registered endpoints of one robot.
#[derive(Debug, Clone)]
pub struct EstopEndpoints {
    endpoints: Vec<Endpoint>,
    /// Endpoints that must be registered (and fresh) before anything moves.
    required: usize,
    /// The longest settle timeout an endpoint may ask for, s.
    max_timeout_s: f64,
    /// State of the challenge generator (SplitMix64), seeded per run.
    seed: u64,
}

/// The most endpoints one robot keeps (each operator may hold several keepers).
const MAX_ENDPOINTS: usize = 32;
/// A cut timeout may be at most this many times the settle timeout.
const MAX_CUT_RATIO: f64 = 10.0;

impl EstopEndpoints {
    /// None registered; `required` must be before anything moves; timeouts up to
    /// `max_timeout_s`; challenges drawn from `seed` (distinct per run).
    pub fn new(required: usize, max_timeout_s: f64, seed: u64) -> Self {
        Self { endpoints: Vec::new(), required, max_timeout_s, seed }
    }

    fn next_challenge(&mut self) -> u64 {
        // SplitMix64: distinct values for distinct states, not guessable from a few seen ones
        // without the seed (the channel is authenticated; this only has to defeat replays).
        self.seed = self.seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Registers `operator`'s endpoint `name` (a renewal if it exists); the first challenge.
    pub fn register(
        &mut self,
        operator: &str,
        name: &str,
        timeout_s: f64,
        cut_timeout_s: f64,
        now: f64,
    ) -> Result<u64, RequestError> {
        let bad = |detail: String| Err(RequestError::BadEstopTimeouts { detail });
        if !(timeout_s.is_finite() && timeout_s > 0.0 && timeout_s <= self.max_timeout_s) {
            return bad(format!("timeout_s {timeout_s} must be in (0, {}]", self.max_timeout_s));
        }
        if !(cut_timeout_s.is_finite() && cut_timeout_s > timeout_s && cut_timeout_s <= timeout_s * MAX_CUT_RATIO) {
            return bad(format!(
                "cut_timeout_s {cut_timeout_s} must be in ({timeout_s}, {}]",
                timeout_s * MAX_CUT_RATIO
            ));
        }
        let challenge = self.next_challenge();
        let fresh =
            Endpoint { operator: operator.into(), name: name.into(), timeout_s, cut_timeout_s, last_s: now, challenge };
        let count = self.endpoints.len();
        match self.endpoints.iter_mut().find(|e| e.operator == operator && e.name == name) {
            Some(e) => *e = fresh,
            None if count >= MAX_ENDPOINTS => {
                return bad(format!("this robot keeps at most {MAX_ENDPOINTS} endpoints"));
            }
            None => self.endpoints.push(fresh),
        }
        Ok(challenge)
    }

    /// Counts a check-in that answers the endpoint's last challenge; the next challenge.
    pub fn check_in(&mut self, operator: &str, name: &str, challenge: u64, now: f64) -> Result<u64, RequestError> {
        let next = self.next_challenge();
        let e = self
            .endpoints
            .iter_mut()
            .find(|e| e.operator == operator && e.name == name)
            .ok_or_else(|| RequestError::UnknownEndpoint { endpoint: name.into() })?;
        if e.challenge != challenge {
            return Err(RequestError::StaleCheckIn { endpoint: name.into() });
        }
        e.challenge = next;
        e.last_s = now;
        Ok(next)
    }

    /// Withdraws `operator`'s endpoint `name`.
    pub fn deregister(&mut self, operator: &str, name: &str) -> Result<(), RequestError> {
        let before = self.endpoints.len();
        self.endpoints.retain(|e| !(e.operator == operator && e.name == name));
        if self.endpoints.len() == before {
            return Err(RequestError::UnknownEndpoint { endpoint: name.into() });
        }
        Ok(())
    }

    /// How many are registered.
    pub fn len(&self) -> usize {
        self.endpoints.len()
    }

    /// None registered.
    pub fn is_empty(&self) -> bool {
        self.endpoints.is_empty()
    }

    /// Whether `operator` holds a registered endpoint.
    pub fn held_by(&self, operator: &str) -> bool {
        self.endpoints.iter().any(|e| e.operator == operator)
    }

    /// Endpoints past their settle timeout at `now`, as `operator/name`.
    pub fn silent(&self, now: f64) -> Vec<String> {
        self.endpoints
            .iter()
            .filter(|e| now - e.last_s > e.timeout_s)
            .map(|e| format!("{}/{}", e.operator, e.name))
            .collect()
    }

    /// Every endpoint fresh and enough of them: motion may start.
    pub fn all_fresh(&self, now: f64) -> bool {
        self.endpoints.len() >= self.required && self.silent(now).is_empty()
    }

    /// The strongest demand of any endpoint at `now`.
    pub fn demand(&self, now: f64) -> EstopDemand {
        let cut = self.endpoints.iter().find(|e| now - e.last_s > e.cut_timeout_s);
        if let Some(e) = cut {
            let reason = format!(
                "E-Stop endpoint {}/{} silent for {:.2} s (cut timeout {:.2} s): motors off",
                e.operator,
                e.name,
                now - e.last_s,
                e.cut_timeout_s
            );
            return EstopDemand::Cut { reason };
        }
        if let Some(e) = self.endpoints.iter().find(|e| now - e.last_s > e.timeout_s) {
            let reason = format!(
                "E-Stop endpoint {}/{} silent for {:.2} s (timeout {:.2} s): settling",
                e.operator,
                e.name,
                now - e.last_s,
                e.timeout_s
            );
            return EstopDemand::Settle { reason };
        }
        if self.endpoints.len() < self.required {
            let reason = format!("{} of {} E-Stop endpoints registered", self.endpoints.len(), self.required);
            return EstopDemand::Settle { reason };
        }
        EstopDemand::Fresh
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_silent_endpoint_settles_then_cuts() {
        let mut e = EstopEndpoints::new(0, 5.0, 7);
        assert_eq!(e.demand(0.0), EstopDemand::Fresh, "no endpoint, none required");
        let c = e.register("ann", "keeper", 0.5, 1.5, 0.0).unwrap();
        let c = e.check_in("ann", "keeper", c, 0.4).unwrap();
        assert_eq!(e.demand(0.8), EstopDemand::Fresh);
        assert!(matches!(e.demand(0.95), EstopDemand::Settle { .. }), "0.55 s silent");
        assert!(matches!(e.demand(2.0), EstopDemand::Cut { .. }), "1.6 s silent");
        assert_eq!(e.silent(2.0), ["ann/keeper"]);
        // A fresh check-in makes it fresh again.
        e.check_in("ann", "keeper", c, 2.0).unwrap();
        assert!(e.all_fresh(2.1));
    }

    #[test]
    fn a_replayed_check_in_does_not_count() {
        let mut e = EstopEndpoints::new(0, 5.0, 7);
        let c1 = e.register("ann", "keeper", 0.5, 1.5, 0.0).unwrap();
        let c2 = e.check_in("ann", "keeper", c1, 0.2).unwrap();
        assert_ne!(c1, c2);
        assert_eq!(e.check_in("ann", "keeper", c1, 0.4), Err(RequestError::StaleCheckIn { endpoint: "keeper".into() }));
        assert!(matches!(e.demand(0.8), EstopDemand::Settle { .. }), "the replay did not refresh it");
        // Another operator cannot check in for ann's endpoint, even with its challenge.
        assert!(matches!(e.check_in("bob", "keeper", c2, 0.5), Err(RequestError::UnknownEndpoint { .. })));
    }

    #[test]
    fn required_endpoints_and_bad_timeouts() {
        let mut e = EstopEndpoints::new(1, 2.0, 1);
        assert!(matches!(e.demand(0.0), EstopDemand::Settle { .. }), "one is required");
        assert!(!e.all_fresh(0.0));
        for (t, c) in [(0.0, 1.0), (3.0, 6.0), (0.5, 0.5), (0.5, 9.0), (f64::NAN, 1.0)] {
            assert!(matches!(e.register("ann", "k", t, c, 0.0), Err(RequestError::BadEstopTimeouts { .. })), "{t} {c}");
        }
        e.register("ann", "k", 0.5, 1.0, 0.0).unwrap();
        assert!(e.all_fresh(0.1) && e.held_by("ann") && !e.held_by("bob"));
        e.deregister("ann", "k").unwrap();
        assert!(matches!(e.deregister("ann", "k"), Err(RequestError::UnknownEndpoint { .. })));
    }

    #[test]
    fn challenges_do_not_repeat() {
        let mut e = EstopEndpoints::new(0, 5.0, 42);
        let mut seen = std::collections::BTreeSet::new();
        let mut c = e.register("ann", "k", 1.0, 2.0, 0.0).unwrap();
        for i in 0..1000 {
            assert!(seen.insert(c), "challenge repeated after {i}");
            c = e.check_in("ann", "k", c, 0.0).unwrap();
        }
    }
}
