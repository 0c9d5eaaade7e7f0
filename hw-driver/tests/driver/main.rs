//! The driver's closed loops as one test binary (every test binary instantiates the MPC and the
//! driver anew: one is built once). The lock-step runs are deterministic on any machine and run in `make test`; the
//! real-time runs (`wallclock`, `udp_realtime`) are `#[ignore]`d there, and `make test-realtime`
//! runs only those, one at a time (`--ignored --test-threads=1`), so that no other test shares the
//! cores with them. The allocation-counting tests are a binary of their own (`no_alloc`: its
//! global allocator counts).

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
#[cfg(feature = "mujoco")]
mod udp_realtime;
#[cfg(feature = "mujoco")]
mod wallclock;
