//! One file per subcommand group.

pub mod data;
pub mod eval;
pub mod fuzz;
pub mod introspect;
pub mod launch;
pub mod mesh;
pub mod model;
pub mod node;
pub mod record;
pub mod security;
pub mod train;
pub mod view;
