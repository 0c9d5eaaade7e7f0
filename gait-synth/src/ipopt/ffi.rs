//! Hand-written declarations of Ipopt 3.11's C interface
//! (`/usr/include/coin/IpStdCInterface.h` and `IpReturnCodes_inc.h`).
//!
//! Only the safe wrapper in the parent module uses these. Types follow the
//! 3.11 header exactly: `Number` is `double`, `Index`/`Int` are `int` and
//! `Bool` is an `int` (`TRUE` = 1, `FALSE` = 0). The header's
//! `enum ApplicationReturnStatus` is returned as a plain `int` here so that an
//! unexpected value can never be undefined behaviour on the Rust side.

#![allow(non_camel_case_types, non_snake_case, dead_code)]

use std::os::raw::{c_char, c_int, c_void};

/// Ipopt's floating-point type (`double`).
pub type Number = f64;
/// Ipopt's index type (`int`).
pub type Index = c_int;
/// Ipopt's integer option type (`int`).
pub type Int = c_int;
/// The C interface's boolean (`int`).
pub type Bool = c_int;
/// Opaque user pointer handed back to every callback.
pub type UserDataPtr = *mut c_void;

/// `TRUE` of the C interface.
pub const TRUE: Bool = 1;
/// `FALSE` of the C interface.
pub const FALSE: Bool = 0;

/// Opaque `struct IpoptProblemInfo`.
#[repr(C)]
pub struct IpoptProblemInfo {
    _private: [u8; 0],
}

/// `IpoptProblem`, a pointer to the opaque problem.
pub type IpoptProblem = *mut IpoptProblemInfo;

/// `Eval_F_CB`.
pub type Eval_F_CB = Option<
    unsafe extern "C" fn(n: Index, x: *mut Number, new_x: Bool, obj_value: *mut Number, user_data: UserDataPtr) -> Bool,
>;

/// `Eval_Grad_F_CB`.
pub type Eval_Grad_F_CB = Option<
    unsafe extern "C" fn(n: Index, x: *mut Number, new_x: Bool, grad_f: *mut Number, user_data: UserDataPtr) -> Bool,
>;

/// `Eval_G_CB`.
pub type Eval_G_CB = Option<
    unsafe extern "C" fn(
        n: Index,
        x: *mut Number,
        new_x: Bool,
        m: Index,
        g: *mut Number,
        user_data: UserDataPtr,
    ) -> Bool,
>;

/// `Eval_Jac_G_CB`.
pub type Eval_Jac_G_CB = Option<
    unsafe extern "C" fn(
        n: Index,
        x: *mut Number,
        new_x: Bool,
        m: Index,
        nele_jac: Index,
        iRow: *mut Index,
        jCol: *mut Index,
        values: *mut Number,
        user_data: UserDataPtr,
    ) -> Bool,
>;

/// `Eval_H_CB`.
pub type Eval_H_CB = Option<
    unsafe extern "C" fn(
        n: Index,
        x: *mut Number,
        new_x: Bool,
        obj_factor: Number,
        m: Index,
        lambda: *mut Number,
        new_lambda: Bool,
        nele_hess: Index,
        iRow: *mut Index,
        jCol: *mut Index,
        values: *mut Number,
        user_data: UserDataPtr,
    ) -> Bool,
>;

/// `Intermediate_CB`.
pub type Intermediate_CB = Option<
    unsafe extern "C" fn(
        alg_mod: Index,
        iter_count: Index,
        obj_value: Number,
        inf_pr: Number,
        inf_du: Number,
        mu: Number,
        d_norm: Number,
        regularization_size: Number,
        alpha_du: Number,
        alpha_pr: Number,
        ls_trials: Index,
        user_data: UserDataPtr,
    ) -> Bool,
>;

#[link(name = "ipopt")]
unsafe extern "C" {
    /// `CreateIpoptProblem`; returns NULL on invalid input. Bounds are copied.
    pub fn CreateIpoptProblem(
        n: Index,
        x_L: *mut Number,
        x_U: *mut Number,
        m: Index,
        g_L: *mut Number,
        g_U: *mut Number,
        nele_jac: Index,
        nele_hess: Index,
        index_style: Index,
        eval_f: Eval_F_CB,
        eval_g: Eval_G_CB,
        eval_grad_f: Eval_Grad_F_CB,
        eval_jac_g: Eval_Jac_G_CB,
        eval_h: Eval_H_CB,
    ) -> IpoptProblem;

    /// `FreeIpoptProblem`.
    pub fn FreeIpoptProblem(ipopt_problem: IpoptProblem);

    /// `AddIpoptStrOption`; FALSE if the keyword or value is rejected.
    pub fn AddIpoptStrOption(ipopt_problem: IpoptProblem, keyword: *mut c_char, val: *mut c_char) -> Bool;

    /// `AddIpoptNumOption`; FALSE if the keyword or value is rejected.
    pub fn AddIpoptNumOption(ipopt_problem: IpoptProblem, keyword: *mut c_char, val: Number) -> Bool;

    /// `AddIpoptIntOption`; FALSE if the keyword or value is rejected.
    pub fn AddIpoptIntOption(ipopt_problem: IpoptProblem, keyword: *mut c_char, val: Int) -> Bool;

    /// `OpenIpoptOutputFile`; FALSE if the file cannot be opened.
    pub fn OpenIpoptOutputFile(ipopt_problem: IpoptProblem, file_name: *mut c_char, print_level: Int) -> Bool;

    /// `SetIpoptProblemScaling`.
    pub fn SetIpoptProblemScaling(
        ipopt_problem: IpoptProblem,
        obj_scaling: Number,
        x_scaling: *mut Number,
        g_scaling: *mut Number,
    ) -> Bool;

    /// `SetIntermediateCallback`.
    pub fn SetIntermediateCallback(ipopt_problem: IpoptProblem, intermediate_cb: Intermediate_CB) -> Bool;

    /// `IpoptSolve`; returns an `enum ApplicationReturnStatus` value.
    /// `mult_g`, `mult_x_L`, `mult_x_U` are read as warm-start values when
    /// non-NULL, so they must be initialised.
    pub fn IpoptSolve(
        ipopt_problem: IpoptProblem,
        x: *mut Number,
        g: *mut Number,
        obj_val: *mut Number,
        mult_g: *mut Number,
        mult_x_L: *mut Number,
        mult_x_U: *mut Number,
        user_data: UserDataPtr,
    ) -> c_int;
}
