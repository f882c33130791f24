//! Model predictive control: prediction matrices, the unconstrained gain, the constrained QP,
//! receding horizon with IMC/DMC residual feedback and a per-step solve status.
