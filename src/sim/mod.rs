//! The closed loop: plant + controller model + mismatches + disturbances + seed -> Dataset.
