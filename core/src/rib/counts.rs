//! Storage-class counts of geometric primitives (RISpec 3.2 §5 and the per-primitive tables):
//! how many values a `constant`, `uniform`, `varying`, `vertex`, `facevarying` or `facevertex`
//! parameter must supply, and the check of a parameter list against them.

use super::request::{Class, Param, ParamList, ParamValue, Request, Type};
use serde::{Deserialize, Serialize};

/// Number of values of each storage class a primitive expects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClassCounts {
    /// Always 1.
    pub constant: usize,
    /// Per face / patch / curve.
    pub uniform: usize,
    /// Per patch corner (or vertex for meshes).
    pub varying: usize,
    /// Per control vertex.
    pub vertex: usize,
    /// Per face corner.
    pub facevarying: usize,
    /// Per face corner (3.3's facevertex).
    pub facevertex: usize,
}

impl ClassCounts {
    /// The count for one class.
    pub fn get(&self, class: Class) -> usize {
        match class {
            Class::Constant => self.constant,
            Class::Uniform => self.uniform,
            Class::Varying => self.varying,
            Class::Vertex => self.vertex,
            Class::FaceVarying => self.facevarying,
            Class::FaceVertex => self.facevertex,
        }
    }

    fn new(uniform: usize, varying: usize, vertex: usize, facevarying: usize) -> Self {
        Self { constant: 1, uniform, varying, vertex, facevarying, facevertex: facevarying }
    }
}

/// Number of positions in a parameter list: from `P` (3 floats), `Pw` (4) or `Pz` (1).
pub fn position_count(params: &ParamList) -> Option<usize> {
    for (name, per) in [("P", 3), ("Pw", 4), ("Pz", 1)] {
        if let Some(p) = params.get(name) {
            let per = p.decl.map_or(per, |d| d.scalars_per_value().max(1));
            return Some(p.value.len() / per);
        }
    }
    None
}

fn max_index_plus_one(verts: &[i32]) -> usize {
    verts.iter().copied().max().map_or(0, |m| usize::try_from(m).map_or(0, |m| m + 1))
}

fn sum(v: &[i32]) -> usize {
    v.iter().map(|&n| usize::try_from(n).unwrap_or(0)).sum()
}

/// Patches along one direction of a PatchMesh and the varying count along it.
fn patch_dir(cubic: bool, n: i32, periodic: bool, step: i32) -> (usize, usize) {
    let n = usize::try_from(n).unwrap_or(0);
    let step = usize::try_from(step).unwrap_or(1).max(1);
    let patches = if !cubic {
        if periodic { n } else { n.saturating_sub(1) }
    } else if periodic {
        n / step
    } else if n >= 4 {
        (n - 4) / step + 1
    } else {
        0
    };
    let varying = if periodic { patches } else { patches + 1 };
    (patches, varying)
}

/// Class counts of a geometry request, with the default (bezier, step 3) basis.
/// `None` for requests without primitive variables (non-geometry, Procedural, ObjectInstance,
/// Geometry).
pub fn class_counts(req: &Request) -> Option<ClassCounts> {
    class_counts_with_steps(req, 3, 3)
}

/// Class counts of a geometry request given the current Basis steps (PatchMesh and cubic Curves
/// depend on them).
pub fn class_counts_with_steps(req: &Request, ustep: i32, vstep: i32) -> Option<ClassCounts> {
    Some(match req {
        Request::Polygon { params } => {
            let n = position_count(params)?;
            ClassCounts::new(1, n, n, n)
        }
        Request::GeneralPolygon { nverts, params } => {
            let n = position_count(params).unwrap_or_else(|| sum(nverts));
            ClassCounts::new(1, n, n, n)
        }
        Request::PointsPolygons { nverts, verts, .. } => {
            let nv = max_index_plus_one(verts);
            ClassCounts::new(nverts.len(), nv, nv, sum(nverts))
        }
        Request::PointsGeneralPolygons { nloops, verts, .. } => {
            let nv = max_index_plus_one(verts);
            ClassCounts::new(nloops.len(), nv, nv, verts.len())
        }
        Request::SubdivisionMesh { nverts, verts, .. } => {
            let nv = max_index_plus_one(verts);
            ClassCounts::new(nverts.len(), nv, nv, sum(nverts))
        }
        Request::Patch { kind, .. } => {
            let vertex = if kind == "bicubic" { 16 } else { 4 };
            ClassCounts::new(1, 4, vertex, 4)
        }
        Request::PatchMesh { kind, nu, uwrap, nv, vwrap, .. } => {
            let cubic = kind == "bicubic";
            let (nup, nuv) = patch_dir(cubic, *nu, uwrap == "periodic", ustep);
            let (nvp, nvv) = patch_dir(cubic, *nv, vwrap == "periodic", vstep);
            let vertex = usize::try_from(*nu).unwrap_or(0) * usize::try_from(*nv).unwrap_or(0);
            ClassCounts::new(nup * nvp, nuv * nvv, vertex, nuv * nvv)
        }
        Request::NuPatch { nu, uorder, nv, vorder, .. } => {
            let useg = usize::try_from(nu - uorder + 1).unwrap_or(0);
            let vseg = usize::try_from(nv - vorder + 1).unwrap_or(0);
            let vertex = usize::try_from(*nu).unwrap_or(0) * usize::try_from(*nv).unwrap_or(0);
            ClassCounts::new(useg * vseg, (useg + 1) * (vseg + 1), vertex, (useg + 1) * (vseg + 1))
        }
        r if r.is_quadric() => ClassCounts::new(1, 4, 4, 4),
        Request::Points { params } => {
            let n = position_count(params)?;
            ClassCounts::new(1, n, n, n)
        }
        Request::Curves { kind, nvertices, wrap, .. } => {
            let periodic = wrap == "periodic";
            let vertex = sum(nvertices);
            let varying = if kind == "cubic" {
                let step = usize::try_from(vstep).unwrap_or(1).max(1);
                nvertices
                    .iter()
                    .map(|&n| {
                        let n = usize::try_from(n).unwrap_or(0);
                        let segs = if periodic {
                            n / step
                        } else if n >= 4 {
                            (n - 4) / step + 1
                        } else {
                            0
                        };
                        if periodic { segs } else { segs + 1 }
                    })
                    .sum()
            } else {
                vertex
            };
            ClassCounts::new(nvertices.len(), varying, vertex, varying)
        }
        Request::Blobby { nleaf, .. } => {
            let n = usize::try_from(*nleaf).unwrap_or(0);
            ClassCounts::new(1, n, n, n)
        }
        _ => return None,
    })
}

/// A parameter whose value count disagrees with its declaration and the primitive's counts.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CountMismatch {
    /// The parameter.
    pub name: String,
    /// Scalars expected.
    pub expected: usize,
    /// Scalars given.
    pub got: usize,
}

/// Checks every declared parameter's scalar count against `counts`.
pub fn check_param_counts(params: &ParamList, counts: &ClassCounts) -> Vec<CountMismatch> {
    params
        .0
        .iter()
        .filter_map(|p: &Param| {
            let d = p.decl?;
            let expected = counts.get(d.class) * d.scalars_per_value();
            let got = p.value.len();
            // A string-typed value carries one string per element.
            let type_ok = matches!((&p.value, d.ty), (ParamValue::Str(_), Type::String) | (ParamValue::Float(_) | ParamValue::Int(_), _));
            (got != expected || !type_ok).then(|| CountMismatch { name: p.name.clone(), expected, got })
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::rib::request::{Decl, Param};

    fn p(n: usize) -> ParamList {
        ParamList(vec![Param { name: "P".into(), decl: Some(Decl { class: Class::Vertex, ty: Type::Point, array: 1 }), value: ParamValue::Float(vec![0.0; n * 3]) }])
    }

    #[test]
    fn points_polygons_counts() {
        let r = Request::PointsPolygons { nverts: vec![3, 4], verts: vec![0, 1, 2, 1, 2, 3, 4], params: p(5) };
        assert_eq!(class_counts(&r), Some(ClassCounts { constant: 1, uniform: 2, varying: 5, vertex: 5, facevarying: 7, facevertex: 7 }));
    }

    #[test]
    fn patch_mesh_counts_follow_steps_and_wrap() {
        let mk = |kind: &str, nu, uw: &str, nv, vw: &str| Request::PatchMesh { kind: kind.into(), nu, uwrap: uw.into(), nv, vwrap: vw.into(), params: ParamList::default() };
        // 7x4 bezier nonperiodic: 2x1 patches, varying 3x2.
        let c = class_counts(&mk("bicubic", 7, "nonperiodic", 4, "nonperiodic")).unwrap();
        assert_eq!((c.uniform, c.varying, c.vertex), (2, 6, 28));
        // b-spline step 1, periodic in u with 6 points: 6 patches around, varying 6.
        let c = class_counts_with_steps(&mk("bicubic", 6, "periodic", 4, "nonperiodic"), 1, 1).unwrap();
        assert_eq!((c.uniform, c.varying), (6, 12));
        let c = class_counts(&mk("bilinear", 3, "nonperiodic", 2, "periodic")).unwrap();
        assert_eq!((c.uniform, c.varying, c.vertex), (4, 6, 6));
    }

    #[test]
    fn cubic_curves_varying_counts() {
        let r = Request::Curves { kind: "cubic".into(), nvertices: vec![4, 7], wrap: "nonperiodic".into(), params: ParamList::default() };
        let c = class_counts(&r).unwrap();
        assert_eq!((c.uniform, c.varying, c.vertex), (2, 5, 11));
    }

    #[test]
    fn mismatch_reports_expected_and_got() {
        let mut params = p(4);
        params.0.push(Param { name: "Cs".into(), decl: Some(Decl { class: Class::Varying, ty: Type::Color, array: 1 }), value: ParamValue::Float(vec![1.0; 9]) });
        let counts = class_counts(&Request::Polygon { params: params.clone() }).unwrap();
        assert_eq!(check_param_counts(&params, &counts), vec![CountMismatch { name: "Cs".into(), expected: 12, got: 9 }]);
    }

    proptest::proptest! {
        #[test]
        fn patch_mesh_vertex_count_is_nu_times_nv(nu in 4i32..40, nv in 4i32..40, step in 1i32..4) {
            let r = Request::PatchMesh { kind: "bicubic".into(), nu, uwrap: "nonperiodic".into(), nv, vwrap: "nonperiodic".into(), params: ParamList::default() };
            let c = class_counts_with_steps(&r, step, step).unwrap();
            proptest::prop_assert_eq!(c.vertex, (nu * nv) as usize);
            let up = ((nu - 4) / step + 1) as usize;
            let vp = ((nv - 4) / step + 1) as usize;
            proptest::prop_assert_eq!(c.uniform, up * vp);
            proptest::prop_assert_eq!(c.varying, (up + 1) * (vp + 1));
        }
    }
}
