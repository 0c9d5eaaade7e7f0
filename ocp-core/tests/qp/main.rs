//! The structured QP's tests as one binary (each test binary instantiates the Riccati solver's
//! kernels anew at the tests' optimization level): the recursion against the dense solution and
//! its errors (`riccati`), against Clarabel (`clarabel`), and without allocation (`no_alloc`: its
//! counting global allocator counts only the thread that solves, so the other tests do not
//! disturb it).

mod clarabel;
mod no_alloc;
mod riccati;
