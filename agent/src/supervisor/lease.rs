//! Who may approve plans and change the mode of one robot.

use serde::{Deserialize, Serialize};

/// The right of one operator to command one robot, kept alive by heartbeats.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Lease {
    /// The operator's name, as its commands carry it.
    pub holder: String,
    /// Increases every time the lease changes hands, so a command sent under an old lease can
    /// be told apart from one sent under the current one.
    pub epoch: u64,
    /// Robot clock, s, after which the lease lapses without a heartbeat.
    pub expires_at: f64,
}

/// The lease of one robot: at most one holder at a time.
#[derive(Debug, Clone, Default)]
pub struct LeaseTable {
    current: Option<Lease>,
    epoch: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub enum LeaseRefusal {
    HeldBy(String),
    NotHeld,
}

impl LeaseTable {
    /// The lease as it stands, if anyone holds it (a lapsed one is held until
    /// [`LeaseTable::expire`] drops it).
    pub fn current(&self) -> Option<&Lease> {
        self.current.as_ref()
    }

    /// Drop a lease whose holder stopped sending heartbeats; returns the lapsed holder.
    pub fn expire(&mut self, now: f64) -> Option<Lease> {
        match &self.current {
            Some(l) if now > l.expires_at => self.current.take(),
            _ => None,
        }
    }

    /// Drop the lease if `operator` holds it (its process is gone); returns the lease dropped.
    pub fn drop_holder(&mut self, operator: &str) -> Option<Lease> {
        if self.is_held_by(operator) {
            self.current.take()
        } else {
            None
        }
    }

    /// Whether `operator` holds the lease now.
    pub fn is_held_by(&self, operator: &str) -> bool {
        self.current.as_ref().is_some_and(|l| l.holder == operator)
    }

    /// Take a free lease, or another operator's when `force` is set (an explicit take-over).
    pub fn take(&mut self, operator: &str, force: bool, now: f64, ttl: f64) -> Result<&Lease, LeaseRefusal> {
        if let Some(l) = &self.current {
            if l.holder != operator && !force {
                return Err(LeaseRefusal::HeldBy(l.holder.clone()));
            }
            if l.holder == operator {
                // Re-taking one's own lease is a heartbeat, not a new epoch.
                let epoch = l.epoch;
                self.current = Some(Lease { holder: operator.to_string(), epoch, expires_at: now + ttl });
                return self.current.as_ref().ok_or(LeaseRefusal::NotHeld);
            }
        }
        self.epoch += 1;
        self.current = Some(Lease { holder: operator.to_string(), epoch: self.epoch, expires_at: now + ttl });
        self.current.as_ref().ok_or(LeaseRefusal::NotHeld)
    }

    /// Keeps the holder's lease alive until `now + ttl` (robot clock, s); refused to anyone
    /// else, and when nobody holds it.
    pub fn heartbeat(&mut self, operator: &str, now: f64, ttl: f64) -> Result<(), LeaseRefusal> {
        match &mut self.current {
            Some(l) if l.holder == operator => {
                l.expires_at = now + ttl;
                Ok(())
            }
            Some(l) => Err(LeaseRefusal::HeldBy(l.holder.clone())),
            None => Err(LeaseRefusal::NotHeld),
        }
    }

    /// Extends the lease if `operator` holds it; returns whether it did.
    pub fn extend_if_held(&mut self, operator: &str, now: f64, ttl: f64) -> bool {
        match &mut self.current {
            Some(l) if l.holder == operator => {
                l.expires_at = now + ttl;
                true
            }
            _ => false,
        }
    }

    /// The holder gives the lease up; refused to anyone else, and when nobody holds it. The
    /// epoch is kept, so the next holder's is higher.
    pub fn release(&mut self, operator: &str) -> Result<(), LeaseRefusal> {
        match &self.current {
            Some(l) if l.holder == operator => {
                self.current = None;
                Ok(())
            }
            Some(l) => Err(LeaseRefusal::HeldBy(l.holder.clone())),
            None => Err(LeaseRefusal::NotHeld),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gone_holder_loses_the_lease_and_nobody_else_does() {
        let mut t = LeaseTable::default();
        t.take("ann", false, 0.0, 5.0).unwrap();
        assert_eq!(t.drop_holder("bob"), None);
        assert!(t.is_held_by("ann"));
        assert_eq!(t.drop_holder("ann").map(|l| l.holder), Some("ann".to_string()));
        assert_eq!(t.current(), None);
        // The next holder's epoch is higher.
        assert_eq!(t.take("bob", false, 1.0, 5.0).map(|l| l.epoch), Ok(2));
    }

    #[test]
    fn one_holder_at_a_time_and_explicit_take_over() {
        let mut t = LeaseTable::default();
        assert_eq!(t.take("ann", false, 0.0, 5.0).map(|l| l.epoch), Ok(1));
        assert_eq!(t.take("bob", false, 1.0, 5.0), Err(LeaseRefusal::HeldBy("ann".into())));
        assert_eq!(t.take("bob", true, 1.0, 5.0).map(|l| l.epoch), Ok(2));
        assert!(t.is_held_by("bob"));
        assert_eq!(t.release("ann"), Err(LeaseRefusal::HeldBy("bob".into())));
        assert_eq!(t.release("bob"), Ok(()));
        assert_eq!(t.release("bob"), Err(LeaseRefusal::NotHeld));
    }

    #[test]
    fn lapses_without_heartbeat() {
        let mut t = LeaseTable::default();
        let _ = t.take("ann", false, 0.0, 2.0);
        assert_eq!(t.heartbeat("ann", 1.5, 2.0), Ok(()));
        assert!(t.expire(3.0).is_none(), "heartbeat at 1.5 keeps it until 3.5");
        assert_eq!(t.expire(3.6).map(|l| l.holder), Some("ann".to_string()));
        assert!(t.current().is_none());
    }
}
