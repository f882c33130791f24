//! Identification: ARX and FIR least squares with several inputs, prediction, PPE, criteria
//! and order search.
