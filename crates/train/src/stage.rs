//! The paper's two training stages.

use serde::{Deserialize, Serialize};

/// Which of the paper's two training stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    /// Pretrain the background module on object masks.
    Background,
    /// Train the main network, the background module frozen but for its last decoder layer.
    Main,
}
