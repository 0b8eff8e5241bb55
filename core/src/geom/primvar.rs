//! Primitive variables: collection from a parameter list (with count checks, validation and
//! transformation to camera space) and interpolation onto grids with RISpec class semantics.

use super::GeomError;
use crate::attrs::Attributes;
use crate::grid::Grid;
use crate::rib::request::{Class, ParamList, ParamValue, Type};
use glam::{Mat3, Mat4, Vec3};
use serde::{Deserialize, Serialize};

/// Where a primitive variable's interpolated values go on a grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum VarRole {
    /// Surface color → `grid.cs`.
    Cs,
    /// Surface opacity → `grid.os`.
    Os,
    /// Texture coordinate s → `grid.s`.
    S,
    /// Texture coordinate t → `grid.t`.
    T,
    /// Both texture coordinates → `grid.s`, `grid.t`.
    St,
    /// Shading normal → `grid.n`.
    N,
    /// Any other declared variable → a [`crate::grid::GridVar`].
    User,
}

/// One primitive variable, in camera space where its type calls for it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrimVar {
    /// Name as declared.
    pub name: String,
    /// Destination on the grid.
    pub role: VarRole,
    /// Storage class.
    pub class: Class,
    /// Scalars per value.
    pub width: u32,
    /// Values, `width` scalars each, laid out per class (for vertex variables of bicubic patches:
    /// 16 Bezier control values per patch).
    pub values: Vec<f32>,
}

/// How many values each storage class needs for one primitive request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ClassCounts {
    /// Uniform values.
    pub uniform: usize,
    /// Varying values.
    pub varying: usize,
    /// Vertex values.
    pub vertex: usize,
    /// Face-varying values.
    pub facevarying: usize,
}

impl ClassCounts {
    /// Values needed for `class`.
    pub fn of(&self, class: Class) -> usize {
        match class {
            Class::Constant => 1,
            Class::Uniform => self.uniform,
            Class::Varying => self.varying,
            Class::Vertex => self.vertex,
            Class::FaceVarying | Class::FaceVertex => self.facevarying,
        }
    }
}

/// Where the values of one piece live, for one storage class.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lookup {
    /// One value (constant or uniform) at this value index.
    Single(usize),
    /// Four values at the piece's parametric corners (u,v) = (0,0), (1,0), (0,1), (1,1).
    Corners([usize; 4]),
    /// Sixteen Bezier control values starting at this value index (u fastest).
    Bezier(usize),
}

/// Names handled by the geometry itself, never carried as variables.
const POSITION_NAMES: [&str; 3] = ["P", "Pw", "Pz"];

/// Checks that every value is finite.
pub fn check_finite(name: &str, v: &[f32]) -> Result<(), GeomError> {
    if v.iter().all(|x| x.is_finite()) { Ok(()) } else { Err(GeomError::Invalid(format!("non-finite value in \"{name}\""))) }
}

/// Reads the positions of a primitive from "P" (or "Pw", divided by w), in object space.
/// `pz` allows "Pz" heightfields, whose x and y come from `pz_xy(i)`.
pub fn positions(params: &ParamList, count: usize, pz_xy: Option<&dyn Fn(usize) -> (f32, f32)>) -> Result<Vec<Vec3>, GeomError> {
    if let Some(p) = params.floats("P") {
        expect_len("P", count * 3, p.len())?;
        check_finite("P", &p)?;
        return Ok(p.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect());
    }
    if let Some(p) = params.floats("Pw") {
        expect_len("Pw", count * 4, p.len())?;
        check_finite("Pw", &p)?;
        let mut out = Vec::with_capacity(count);
        for c in p.chunks_exact(4) {
            if c[3] == 0.0 {
                return Err(GeomError::Invalid("\"Pw\" with w = 0".into()));
            }
            out.push(Vec3::new(c[0], c[1], c[2]) / c[3]);
        }
        return Ok(out);
    }
    if let (Some(p), Some(xy)) = (params.floats("Pz"), pz_xy) {
        expect_len("Pz", count, p.len())?;
        check_finite("Pz", &p)?;
        return Ok(p
            .iter()
            .enumerate()
            .map(|(i, &z)| {
                let (x, y) = xy(i);
                Vec3::new(x, y, z)
            })
            .collect());
    }
    Err(GeomError::Missing("P".into()))
}

/// Number of points given by "P"/"Pw"/"Pz" (for meshes whose vertex count comes from the data).
pub fn position_count(params: &ParamList) -> Result<usize, GeomError> {
    if let Some(p) = params.get("P") {
        return Ok(p.value.len() / 3);
    }
    if let Some(p) = params.get("Pw") {
        return Ok(p.value.len() / 4);
    }
    Err(GeomError::Missing("P".into()))
}

fn expect_len(name: &str, expected: usize, got: usize) -> Result<(), GeomError> {
    if expected == got { Ok(()) } else { Err(GeomError::ParamCount { name: name.into(), expected, got }) }
}

/// Transforms object-space points to camera space, rejecting results that overflowed. Under a
/// projective transform (a `Perspective` in the stack) the points are divided by w, which maps
/// lines to lines: exact for polygons, points and linear curves, the projected control points for
/// curved patches (see docs/rib-support.md); a point at or behind that projection's eye plane
/// refuses the primitive.
pub fn to_camera(points: &mut [Vec3], m: &Mat4) -> Result<(), GeomError> {
    let projective = crate::math::is_projective(m);
    for p in points.iter_mut() {
        if projective && crate::math::homogeneous_w(m, *p) <= crate::math::MIN_PROJECTIVE_W {
            return Err(behind_perspective_eye());
        }
        *p = crate::math::map_point(m, *p);
        if !p.is_finite() {
            return Err(GeomError::Invalid("position not finite in camera space".into()));
        }
    }
    Ok(())
}

/// The refusal of a primitive reaching to or behind the eye plane of a `Perspective` in its
/// transform (where the division by w would mirror it).
pub fn behind_perspective_eye() -> GeomError {
    GeomError::NotDrawable("reaches to or behind the eye plane of a Perspective in its transform, where dividing by w would mirror it".into())
}

/// Collects every primitive variable except the positions, checking counts against `counts` and
/// transforming points, vectors and normals by `m` (object → camera).
pub fn collect(params: &ParamList, counts: &ClassCounts, m: &Mat4) -> Result<Vec<PrimVar>, GeomError> {
    let mut vars = collect_in_object_space(params, counts)?;
    vars_to_camera(params, &mut vars, m)?;
    Ok(vars)
}

/// [`collect`] without the transformation: every value as given, in object space (patches convert
/// their bases there first, because a basis without partition of unity does not commute with a
/// translation).
pub fn collect_in_object_space(params: &ParamList, counts: &ClassCounts) -> Result<Vec<PrimVar>, GeomError> {
    let mut out: Vec<PrimVar> = Vec::new();
    for p in &params.0 {
        if POSITION_NAMES.contains(&p.name.as_str()) {
            continue;
        }
        let Some(decl) = p.decl else { continue };
        if matches!(decl.ty, Type::String) || matches!(p.value, ParamValue::Str(_)) {
            continue;
        }
        let Some(vals) = p.value.as_floats() else { continue };
        let width = decl.scalars_per_value();
        let expected = counts.of(decl.class) * width;
        expect_len(&p.name, expected, vals.len())?;
        check_finite(&p.name, &vals)?;
        let role = match (p.name.as_str(), width) {
            ("Cs", 3) => VarRole::Cs,
            ("Os", 3) => VarRole::Os,
            ("s", 1) => VarRole::S,
            ("t", 1) => VarRole::T,
            ("st", 2) => VarRole::St,
            ("N", 3) => VarRole::N,
            _ => VarRole::User,
        };
        // The last of several same-named entries wins (RISpec).
        out.retain(|v| v.name != p.name);
        out.push(PrimVar { name: p.name.clone(), role, class: decl.class, width: width as u32, values: vals.into_owned() });
    }
    Ok(out)
}

/// Transforms the points, vectors, normals and hpoints among `vars` (collected from `params` by
/// [`collect_in_object_space`]) by `m` (object → camera); other types are left as they are.
pub fn vars_to_camera(params: &ParamList, vars: &mut [PrimVar], m: &Mat4) -> Result<(), GeomError> {
    let normal_m = Mat3::from_mat4(*m).inverse().transpose();
    let projective = crate::math::is_projective(m);
    for var in vars.iter_mut() {
        // The entry that won in `collect_in_object_space`: the last of that name.
        let Some(ty) = params.0.iter().rev().find(|p| p.name == var.name).and_then(|p| p.decl).map(|d| d.ty) else { continue };
        // A projective map turns normals by its Jacobian, which differs from point to point;
        // the surface's own normal (exact under the division by w) shades instead of a given N.
        if projective && var.role == VarRole::N {
            var.role = VarRole::User;
        }
        if ty.components() == 3 {
            for c in var.values.chunks_exact_mut(3) {
                let v = Vec3::new(c[0], c[1], c[2]);
                let t = match ty {
                    Type::Point => crate::math::map_point(m, v),
                    Type::Vector => m.transform_vector3(v),
                    Type::Normal => normal_m * v,
                    _ => v,
                };
                c.copy_from_slice(&t.to_array());
            }
        } else if ty == Type::HPoint {
            for c in var.values.chunks_exact_mut(4) {
                let t = *m * glam::Vec4::new(c[0], c[1], c[2], c[3]);
                c.copy_from_slice(&t.to_array());
            }
        } else {
            continue;
        }
        check_finite(&var.name, &var.values)?;
    }
    Ok(())
}

impl PrimVar {
    /// Evaluates component `c` at piece parameters (u, v).
    #[inline]
    fn eval(&self, look: Lookup, c: usize, u: f32, v: f32) -> f32 {
        let w = self.width as usize;
        let at = |i: usize| self.values.get(i * w + c).copied().unwrap_or(0.0);
        match look {
            Lookup::Single(i) => at(i),
            Lookup::Corners([a, b, d, e]) => (1.0 - v) * ((1.0 - u) * at(a) + u * at(b)) + v * ((1.0 - u) * at(d) + u * at(e)),
            Lookup::Bezier(base) => {
                let (wu, _) = super::basis::bernstein(u);
                let (wv, _) = super::basis::bernstein(v);
                let mut s = 0.0;
                for (j, wvj) in wv.iter().enumerate() {
                    let mut row = 0.0;
                    for (i, wui) in wu.iter().enumerate() {
                        row += wui * at(base + j * 4 + i);
                    }
                    s += wvj * row;
                }
                s
            }
        }
    }
}

/// Whether `vars` give `s` and `t` (as "s", "t" or "st").
pub fn given_st(vars: &[PrimVar]) -> (bool, bool) {
    vars.iter().fold((false, false), |(s, t), v| match v.role {
        VarRole::S => (true, t),
        VarRole::T => (s, true),
        VarRole::St => (true, true),
        _ => (s, t),
    })
}

/// Fills `s`, `t` from the attributes' texture coordinates at the grid's `u`, `v`, each unless
/// `vars` gives it.
pub fn fill_default_st(vars: &[PrimVar], attrs: &Attributes, grid: &mut Grid) {
    let (has_s, has_t) = given_st(vars);
    let [s1, t1, s2, t2, s3, t3, s4, t4] = attrs.texture_coords;
    for k in 0..grid.len() {
        let (u, v) = (grid.u[k], grid.v[k]);
        if !has_s {
            grid.s[k] = (1.0 - v) * ((1.0 - u) * s1 + u * s2) + v * ((1.0 - u) * s3 + u * s4);
        }
        if !has_t {
            grid.t[k] = (1.0 - v) * ((1.0 - u) * t1 + u * t2) + v * ((1.0 - u) * t3 + u * t4);
        }
    }
}

/// Fills `cs`, `os`, `s`, `t`, user variables and (when "N" is given) `n` on a grid whose
/// `u`, `v` hold piece parameters and whose `ng` is already final (`n` defaults to it).
pub fn fill_grid(vars: &[PrimVar], lookup: &dyn Fn(Class) -> Lookup, attrs: &Attributes, grid: &mut Grid) {
    let len = grid.len();
    let [s1, t1, s2, t2, s3, t3, s4, t4] = attrs.texture_coords;
    for k in 0..len {
        let (u, v) = (grid.u[k], grid.v[k]);
        grid.s[k] = (1.0 - v) * ((1.0 - u) * s1 + u * s2) + v * ((1.0 - u) * s3 + u * s4);
        grid.t[k] = (1.0 - v) * ((1.0 - u) * t1 + u * t2) + v * ((1.0 - u) * t3 + u * t4);
    }
    grid.cs.fill(Vec3::from(attrs.color));
    grid.os.fill(Vec3::from(attrs.opacity));
    grid.n.copy_from_slice(&grid.ng);
    for var in vars {
        let look = lookup(var.class);
        match var.role {
            VarRole::Cs | VarRole::Os | VarRole::N => {
                for k in 0..len {
                    let (u, v) = (grid.u[k], grid.v[k]);
                    let x = Vec3::new(var.eval(look, 0, u, v), var.eval(look, 1, u, v), var.eval(look, 2, u, v));
                    match var.role {
                        VarRole::Cs => grid.cs[k] = x,
                        VarRole::Os => grid.os[k] = x,
                        // A zero or broken user normal would poison shading: keep Ng there.
                        _ if x.length_squared() > 0.0 && x.is_finite() => grid.n[k] = x,
                        _ => {}
                    }
                }
            }
            VarRole::S | VarRole::T | VarRole::St => {
                for k in 0..len {
                    let (u, v) = (grid.u[k], grid.v[k]);
                    let a = var.eval(look, 0, u, v);
                    match var.role {
                        VarRole::S => grid.s[k] = a,
                        VarRole::T => grid.t[k] = a,
                        _ => {
                            grid.s[k] = a;
                            grid.t[k] = var.eval(look, 1, u, v);
                        }
                    }
                }
            }
            VarRole::User => {
                let w = var.width as usize;
                let mut out = grid.new_var(&var.name, w);
                for k in 0..len {
                    let (u, v) = (grid.u[k], grid.v[k]);
                    for (c, o) in out.values[k * w..(k + 1) * w].iter_mut().enumerate() {
                        *o = var.eval(look, c, u, v);
                    }
                }
                grid.vars.push(out);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rib::request::{Decl, Param};

    fn param(name: &str, class: Class, ty: Type, v: Vec<f32>) -> Param {
        Param { name: name.into(), decl: Some(Decl { class, ty, array: 1 }), value: ParamValue::Float(v) }
    }

    #[test]
    fn count_mismatch_is_reported() {
        let pl = ParamList(vec![param("Cs", Class::Varying, Type::Color, vec![1.0; 9])]);
        let counts = ClassCounts { uniform: 1, varying: 4, vertex: 4, facevarying: 4 };
        let e = collect(&pl, &counts, &Mat4::IDENTITY).expect_err("must fail");
        assert_eq!(e, GeomError::ParamCount { name: "Cs".into(), expected: 12, got: 9 });
    }

    #[test]
    fn points_are_transformed_and_colors_are_not() {
        let pl = ParamList(vec![param("Cs", Class::Constant, Type::Color, vec![0.5, 0.25, 1.0]), param("Pref", Class::Constant, Type::Point, vec![1.0, 2.0, 3.0])]);
        let counts = ClassCounts { uniform: 1, varying: 4, vertex: 4, facevarying: 4 };
        let m = Mat4::from_translation(Vec3::new(0.0, 0.0, 10.0));
        let v = collect(&pl, &counts, &m).expect("valid");
        assert_eq!(v[0].role, VarRole::Cs);
        assert_eq!(v[0].values, vec![0.5, 0.25, 1.0]);
        assert_eq!(v[1].role, VarRole::User);
        assert_eq!(v[1].values, vec![1.0, 2.0, 13.0]);
    }

    #[test]
    fn hpoints_are_transformed_homogeneously() {
        let pl = ParamList(vec![param("Ph", Class::Constant, Type::HPoint, vec![1.0, 2.0, 3.0, 2.0])]);
        let counts = ClassCounts { uniform: 1, varying: 4, vertex: 4, facevarying: 4 };
        let m = Mat4::from_translation(Vec3::new(0.0, 0.0, 10.0));
        let v = collect(&pl, &counts, &m).expect("valid");
        assert_eq!(v[0].values, vec![1.0, 2.0, 23.0, 2.0]);
    }

    #[test]
    fn non_finite_positions_are_invalid() {
        let pl = ParamList(vec![param("P", Class::Vertex, Type::Point, vec![0.0, f32::NAN, 0.0])]);
        assert!(matches!(positions(&pl, 1, None), Err(GeomError::Invalid(_))));
        let pl = ParamList(vec![]);
        assert_eq!(positions(&pl, 1, None), Err(GeomError::Missing("P".into())));
    }

    #[test]
    fn homogeneous_points_are_divided() {
        let pl = ParamList(vec![param("Pw", Class::Vertex, Type::HPoint, vec![2.0, 4.0, 6.0, 2.0])]);
        assert_eq!(positions(&pl, 1, None).expect("valid"), vec![Vec3::new(1.0, 2.0, 3.0)]);
    }
}
