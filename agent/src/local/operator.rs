//! Who answers a supervised plan on this machine: the person at the terminal, or nobody.

use legi_legipulation::Plan;
use std::io::{BufRead, IsTerminal, Write};

/// Decides on a plan waiting for approval. The answer goes to the loop as a command (the
/// lease and an approval, or an abort), like any operator's.
pub trait LocalOperator {
    /// True to approve `plan`.
    fn approve(&mut self, plan: &Plan, plan_id: &str) -> bool;
}

/// Asks on the terminal, showing what is being approved; without a terminal the answer is no.
pub struct TerminalOperator;

impl LocalOperator for TerminalOperator {
    fn approve(&mut self, plan: &Plan, plan_id: &str) -> bool {
        eprintln!(
            "plan {plan_id}: behaviour {}, {:.2} s, legs {:?}",
            plan.behaviour,
            plan.duration,
            plan.legs.iter().map(|l| l.leg).collect::<Vec<_>>()
        );
        for l in &plan.effort.legs {
            eprintln!(
                "  predicted peak effort {}: {:?} mA{}",
                l.leg,
                l.peak_effort_ma.map(|e| e.round()),
                if l.over_threshold { "  (OVER THE THRESHOLD)" } else { "" }
            );
        }
        if !std::io::stdin().is_terminal() {
            eprintln!("no terminal to ask on: not approved (use --mode autonomous to run unattended)");
            return false;
        }
        eprint!("approve plan {plan_id}? [y/N] ");
        // A prompt that does not show is still answered from the line typed.
        if let Err(e) = std::io::stderr().flush() {
            eprintln!("(cannot show the prompt: {e})");
        }
        let mut line = String::new();
        let ok = std::io::stdin().lock().read_line(&mut line).is_ok();
        ok && matches!(line.trim(), "y" | "Y" | "yes")
    }
}

/// Nobody to ask: every plan is declined (an autonomous loop never asks).
pub struct Nobody;

impl LocalOperator for Nobody {
    fn approve(&mut self, _plan: &Plan, _plan_id: &str) -> bool {
        false
    }
}
