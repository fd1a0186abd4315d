//! The two transformers a method is applied to, each its own copy.

use crate::device::Backend;
use crate::model::transformer::TransformerNet;
use crate::model::ActorCritic;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Net {
    /// The actor.
    Mu,
    /// The critic.
    V,
}

pub const NETS: [Net; 2] = [Net::Mu, Net::V];

impl Net {
    /// The state_dict prefix, with its dot: `mu_net.`.
    pub fn prefix(self) -> &'static str {
        match self {
            Net::Mu => "mu_net.",
            Net::V => "v_net.",
        }
    }
    /// peft's `target_networks` entry: `mu_net`.
    pub fn name(self) -> &'static str {
        self.prefix().trim_end_matches('.')
    }
    pub fn from_name(s: &str) -> Option<Net> {
        NETS.iter().copied().find(|n| n.name() == s)
    }
    pub fn get<B: Backend>(self, m: &ActorCritic<B>) -> &TransformerNet {
        match self {
            Net::Mu => &m.mu_net,
            Net::V => &m.v_net,
        }
    }
    pub fn get_mut<B: Backend>(self, m: &mut ActorCritic<B>) -> &mut TransformerNet {
        match self {
            Net::Mu => &mut m.mu_net,
            Net::V => &mut m.v_net,
        }
    }
}
