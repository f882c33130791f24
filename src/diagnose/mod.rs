//! Diagnosis: the cause of each flagged submodel, the extended model and the improvement it
//! brings on held-out data.
