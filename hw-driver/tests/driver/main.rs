//! The driver's closed loops, run lock-step (deterministic on any machine), as one test binary
//! (each binary instantiates the MPC and the driver anew at the tests' optimization level: one
//! binary instead of nine took minutes off `make test`'s build). The real-time and the
//! allocation-counting tests stay binaries of their own (`driver_wallclock`, `driver_udp`,
//! `driver_no_alloc`, `solve_no_alloc`): they must not share a process with other tests.

#[cfg(feature = "mujoco")]
#[path = "../driver_setup/mod.rs"]
mod driver_setup;

#[cfg(feature = "mujoco")]
mod clock_origin;
#[cfg(feature = "mujoco")]
mod closed_loop;
#[cfg(feature = "mujoco")]
mod contact_events;
#[cfg(feature = "mujoco")]
mod friction;
#[cfg(feature = "mujoco")]
mod hzd_pd;
#[cfg(feature = "mujoco")]
mod legs;
mod nominal;
#[cfg(feature = "mujoco")]
mod safety;
#[cfg(feature = "mujoco")]
mod udp_lockstep;
