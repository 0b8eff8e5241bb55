//! The standard surface shaders as shading-language source, for where a compiled program is
//! needed and the scene ships no `.sl` file for them: a layer of a layered shader
//! ([`super::layers`]) must be a program, while a plain `Surface "matte"` runs the faster
//! built-in Rust form (`crate::shade`).
//!
//! The texts are ours, written from RISpec's definitions of the standard shaders (Appendix A),
//! with what the built-in forms follow: PRMan's specular exponent lives in `specular()` itself,
//! and `defaultsurface` is the reference renderers' `Cs * (.2 + .8 d²)`. A test renders each
//! against its built-in form.

/// The source of standard surface `name`, if it is one.
pub fn surface_source(name: &str) -> Option<&'static str> {
    Some(match name {
        "constant" => "surface constant() { Oi = Os; Ci = Os * Cs; }",
        "matte" => {
            "surface matte(float Ka = 1, Kd = 1;) {
                normal Nf = faceforward(normalize(N), I);
                Oi = Os;
                Ci = Os * Cs * (Ka * ambient() + Kd * diffuse(Nf));
            }"
        }
        "metal" => {
            "surface metal(float Ka = 1, Ks = 1, roughness = .1;) {
                normal Nf = faceforward(normalize(N), I);
                vector V = -normalize(I);
                Oi = Os;
                Ci = Os * Cs * (Ka * ambient() + Ks * specular(Nf, V, roughness));
            }"
        }
        "shinymetal" => {
            "surface shinymetal(float Ka = 1, Ks = 1, Kr = 1, roughness = .1; string texturename = \"\";) {
                normal Nf = faceforward(normalize(N), I);
                vector V = -normalize(I);
                color env = 0;
                if (texturename != \"\") {
                    vector D = vtransform(\"world\", reflect(normalize(I), Nf));
                    env = color environment(texturename, D);
                }
                Oi = Os;
                Ci = Os * Cs * (Ka * ambient() + Ks * specular(Nf, V, roughness) + Kr * env);
            }"
        }
        "plastic" => {
            "surface plastic(float Ks = .5, Kd = .5, Ka = 1, roughness = .1; color specularcolor = 1;) {
                normal Nf = faceforward(normalize(N), I);
                vector V = -normalize(I);
                Oi = Os;
                Ci = Os * (Cs * (Ka * ambient() + Kd * diffuse(Nf)) + specularcolor * Ks * specular(Nf, V, roughness));
            }"
        }
        "paintedplastic" => {
            "surface paintedplastic(float Ks = .5, Kd = .5, Ka = 1, roughness = .1; color specularcolor = 1; string texturename = \"\";) {
                normal Nf = faceforward(normalize(N), I);
                vector V = -normalize(I);
                color Ct = Cs;
                if (texturename != \"\") {
                    Ct *= color texture(texturename);
                }
                Oi = Os;
                Ci = Os * (Ct * (Ka * ambient() + Kd * diffuse(Nf)) + specularcolor * Ks * specular(Nf, V, roughness));
            }"
        }
        "defaultsurface" => {
            "surface defaultsurface(float Ka = .2, Kd = .8;) {
                float d = normalize(N) . normalize(I);
                Oi = Os;
                Ci = Os * Cs * (Ka + Kd * d * d);
            }"
        }
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_surface_has_a_source_that_compiles() {
        for &name in crate::rib::support::SURFACES {
            let src = surface_source(name).unwrap_or_else(|| panic!("{name} has no source"));
            let p = super::super::tests::program(src);
            assert_eq!(p.name, name);
        }
        assert!(surface_source("wood").is_none());
    }
}
