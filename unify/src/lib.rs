//! Nothing: this package only turns features on (its Cargo.toml says why).
