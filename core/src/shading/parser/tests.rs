//! Parser tests: precedence, typecasts, every statement form, located errors, the shared
//! shader corpus, and random input that must never panic.

use super::*;
use crate::shading::preprocess::{MemResolver, NoIncludes};

fn ok(src: &str) -> Unit {
    match parse("t.sl", src, &NoIncludes) {
        Ok(u) => u,
        Err(e) => panic!("{e}\n--- source:\n{src}"),
    }
}

fn err(src: &str) -> SlError {
    match parse("t.sl", src, &NoIncludes) {
        Ok(u) => panic!("parsed, but should not have: {u:?}"),
        Err(e) => e,
    }
}

/// An S-expression of an expression, for comparing trees compactly.
fn sx(e: &Expr) -> String {
    let list = |v: &[Expr]| v.iter().map(sx).collect::<Vec<_>>().join(" ");
    match &e.kind {
        ExprKind::Number(v) => format!("{v}"),
        ExprKind::Str(s) => format!("{s:?}"),
        ExprKind::Ident(n) => n.clone(),
        ExprKind::Index { base, index } => format!("([] {} {})", sx(base), sx(index)),
        ExprKind::Call { name, args } => format!("({name} {})", list(args)).replace(" )", ")"),
        ExprKind::Unary { op, expr } => format!("({op:?} {})", sx(expr)),
        ExprKind::Binary { op, lhs, rhs } => {
            let o = match op {
                BinOp::Add => "+",
                BinOp::Sub => "-",
                BinOp::Mul => "*",
                BinOp::Div => "/",
                BinOp::Dot => ".",
                BinOp::Cross => "^",
                BinOp::Eq => "==",
                BinOp::Ne => "!=",
                BinOp::Lt => "<",
                BinOp::Le => "<=",
                BinOp::Gt => ">",
                BinOp::Ge => ">=",
                BinOp::And => "&&",
                BinOp::Or => "||",
            };
            format!("({o} {} {})", sx(lhs), sx(rhs))
        }
        ExprKind::Assign { op, target, value } => format!("({} {} {})", assign_op_str(*op), sx(target), sx(value)),
        ExprKind::IncDec { target, delta, prefix } => {
            format!("({}{} {})", if *prefix { "pre" } else { "post" }, if *delta > 0 { "++" } else { "--" }, sx(target))
        }
        ExprKind::Cond { cond, then, otherwise } => format!("(? {} {} {})", sx(cond), sx(then), sx(otherwise)),
        ExprKind::Cast { ty, space, expr } => match space {
            Some(s) => format!("({} {} {})", ty.keyword(), sx(s), sx(expr)),
            None => format!("({} {})", ty.keyword(), sx(expr)),
        },
        ExprKind::Tuple(v) => format!("(tuple {})", list(v)),
        ExprKind::ArrayLit(v) => format!("{{{}}}", list(v)),
    }
}

/// The expression of `x = <src>;` in a surface shader.
fn expr(src: &str) -> String {
    let u = ok(&format!("surface s() {{ x = {src}; }}"));
    match u.shaders.first().and_then(|s| s.body.first()) {
        Some(Stmt::Expr(Expr { kind: ExprKind::Assign { value, .. }, .. })) => sx(value),
        other => panic!("not an assignment: {other:?}"),
    }
}

/// The body of `surface s() { <src> }`.
fn body(src: &str) -> Vec<Stmt> {
    let mut u = ok(&format!("surface s() {{ {src} }}"));
    u.shaders.pop().map(|s| s.body).unwrap_or_default()
}

#[test]
fn precedence() {
    assert_eq!(expr("a + b * c"), "(+ a (* b c))");
    assert_eq!(expr("a . b * c"), "(* (. a b) c)");
    assert_eq!(expr("a * b . c"), "(* a (. b c))");
    assert_eq!(expr("a ^ b * c"), "(^ a (* b c))");
    assert_eq!(expr("a + b ^ c"), "(+ a (^ b c))");
    assert_eq!(expr("a - b - c"), "(- (- a b) c)");
    assert_eq!(expr("a / b * c"), "(* (/ a b) c)");
    assert_eq!(expr("-a . b"), "(. (Neg a) b)");
    assert_eq!(expr("!a && b || c == d < e"), "(|| (&& (Not a) b) (== c (< d e)))");
    assert_eq!(expr("a ? b : c ? d : e"), "(? a b (? c d e))");
    assert_eq!(expr("a || b ? c + 1 : d"), "(? (|| a b) (+ c 1) d)");
    assert_eq!(expr("y = z += 2"), "(= y (+= z 2))");
    assert_eq!(expr("(a + b) * c"), "(* (+ a b) c)");
    assert_eq!(expr("a[i+1]++ + --b"), "(+ (post++ ([] a (+ i 1))) (pre-- b))");
    assert_eq!(expr("+a - -b"), "(- (Plus a) (Neg b))");
}

#[test]
fn typecasts_and_tuples() {
    assert_eq!(expr("point \"world\" (0,0,0)"), "(point \"world\" (tuple 0 0 0))");
    assert_eq!(expr("color \"hsv\" (h,s,v) * 2"), "(* (color \"hsv\" (tuple h s v)) 2)");
    assert_eq!(expr("color spline(t, a, b, c, d)"), "(color (spline t a b c d))");
    assert_eq!(expr("vector N"), "(vector N)");
    assert_eq!(expr("float -x"), "(float (Neg x))");
    assert_eq!(expr("normal (1,2,3) . I"), "(. (normal (tuple 1 2 3)) I)");
    assert_eq!(expr("matrix \"shader\" 1"), "(matrix \"shader\" 1)");
    assert_eq!(expr("(1,2,3)"), "(tuple 1 2 3)");
    let m = (0..16).map(|i| i.to_string()).collect::<Vec<_>>().join(",");
    assert_eq!(expr(&format!("matrix ({m})")), format!("(matrix (tuple {}))", m.replace(',', " ")));
    assert_eq!(expr("texture(\"x.tx\"[1], s, t)"), "(texture ([] \"x.tx\" 1) s t)");
    assert_eq!(expr("f()[2]"), "([] (f) 2)");
    assert_eq!(expr("comp(Ci, 0)"), "(comp Ci 0)");
    let e = err("surface s() { x = (1, 2); }");
    assert_eq!((e.line, e.col), (1, 19));
    assert!(e.message.contains("3 or 16"), "{e}");
}

#[test]
fn shader_parameters() {
    let u = ok("surface plastic(float Ka = 1, Kd = 0.5; output varying color c = 0;\n\
                uniform string map = \"\"; float arr[3] = {1, 2, 3}; float any[] = {}; )\n{ }");
    let s = &u.shaders[0];
    assert_eq!((s.kind, s.name.as_str()), (ShaderKind::Surface, "plastic"));
    let names: Vec<&str> = s.params.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["Ka", "Kd", "c", "map", "arr", "any"]);
    assert_eq!(s.params[1].ty, TypeSpec { detail: None, base: BaseType::Float });
    assert_eq!(s.params[1].default.as_ref().map(sx).as_deref(), Some("0.5"));
    assert!(s.params[2].output && s.params[2].ty == TypeSpec { detail: Some(Detail::Varying), base: BaseType::Color });
    assert_eq!(s.params[3].ty.detail, Some(Detail::Uniform));
    assert_eq!(s.params[4].array, Some(ArrayLen::Fixed(3)));
    assert_eq!(s.params[4].default.as_ref().map(sx).as_deref(), Some("{1 2 3}"));
    assert_eq!(s.params[5].array, Some(ArrayLen::Unsized));
    assert_eq!((s.params[1].loc.line, s.params[1].loc.col), (1, 31));
    // `,` before a new type starts a new group.
    let u = ok("imager bg(color bgcolor = 1, background = 1, float x = 2) {}\nlight l() {}\nvolume v() {}\n\
                displacement d() {}\ntransformation t() {}");
    assert_eq!(u.shaders[0].params[1].ty.base, BaseType::Color);
    assert_eq!(u.shaders[0].params[2].ty.base, BaseType::Float);
    let kinds: Vec<ShaderKind> = u.shaders.iter().map(|s| s.kind).collect();
    use ShaderKind::*;
    assert_eq!(kinds, [Imager, Light, Volume, Displacement, Transformation]);
}

#[test]
fn functions() {
    let u = ok("float f(float a, b; output color c) { return a; }\n\
                g() { }\nvoid h(varying point p[]) { }\nuniform float k() { return 1; }\n\
                surface s() { float n(float x) { return x; } void m() { } q() { } m(); }");
    let f = &u.functions[0];
    assert_eq!((f.name.as_str(), f.ret.base), ("f", BaseType::Float));
    let ps: Vec<(&str, BaseType, bool)> = f.params.iter().map(|p| (p.name.as_str(), p.ty.base, p.output)).collect();
    assert_eq!(ps, [("a", BaseType::Float, false), ("b", BaseType::Float, false), ("c", BaseType::Color, true)]);
    assert_eq!(u.functions[1].ret, TypeSpec { detail: None, base: BaseType::Void });
    assert_eq!(u.functions[2].params[0].array, Some(ArrayLen::Unsized));
    assert_eq!(u.functions[3].ret.detail, Some(Detail::Uniform));
    let b = &u.shaders[0].body;
    let names: Vec<String> = b
        .iter()
        .map(|s| match s {
            Stmt::Function(f) => format!("{}:{}", f.name, f.ret.base.keyword()),
            Stmt::Expr(e) => sx(e),
            other => format!("{other:?}"),
        })
        .collect();
    assert_eq!(names, ["n:float", "m:void", "q:void", "(m)"]);
}

#[test]
fn statements() {
    let b = body(
        "extern uniform float a; output varying color c = 1, d[2] = {1, 2};\n\
         if (a) x = 1; else { x = 2; }\n\
         while (i < 10) i += 1;\n\
         for (;;) break;\n\
         for (i = 0; i < 3; i++) { continue 2; break 2; }\n\
         return;\n return a + 1;\n\
         illuminance (P, N, PI/2) { Ci += Cl; }\n\
         illuminance (\"spec\", P) ;\n\
         illuminate (from, A, angle) Cl = 1;\n\
         solar () Cl = 1;\n solar (A, 0) {}\n\
         gather (\"illuminance\", P, R, 0, 4, \"surface:Ci\", hit) { c += hit; } else { c += 1; }\n\
         ;\n {}\n f(x);\n",
    );
    let mut i = b.iter();
    match i.next() {
        Some(Stmt::Decls { is_extern: true, output: false, ty, vars, .. }) => {
            assert_eq!(*ty, TypeSpec { detail: Some(Detail::Uniform), base: BaseType::Float });
            assert_eq!(vars.len(), 1);
        }
        other => panic!("{other:?}"),
    }
    match i.next() {
        Some(Stmt::Decls { output: true, vars, .. }) => {
            assert_eq!(vars.iter().map(|v| v.name.as_str()).collect::<Vec<_>>(), ["c", "d"]);
            assert_eq!(vars[1].array, Some(ArrayLen::Fixed(2)));
            assert_eq!(vars[1].init.as_ref().map(sx).as_deref(), Some("{1 2}"));
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(i.next(), Some(Stmt::If { otherwise: Some(b), .. }) if matches!(**b, Stmt::Block(_))));
    assert!(matches!(i.next(), Some(Stmt::While { .. })));
    assert!(matches!(i.next(), Some(Stmt::For { init: None, cond: None, step: None, body }) if matches!(**body, Stmt::Break(1, _))));
    match i.next() {
        Some(Stmt::For { init: Some(_), cond: Some(_), step: Some(s), body }) => {
            assert_eq!(sx(s), "(post++ i)");
            assert!(matches!(&**body, Stmt::Block(v) if matches!(v[..], [Stmt::Continue(2, _), Stmt::Break(2, _)])));
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(i.next(), Some(Stmt::Return(None, _))));
    assert!(matches!(i.next(), Some(Stmt::Return(Some(_), _))));
    assert!(matches!(i.next(), Some(Stmt::Illuminance { args, .. }) if args.len() == 3));
    assert!(matches!(i.next(), Some(Stmt::Illuminance { args, body, .. }) if args.len() == 2 && **body == Stmt::Empty));
    assert!(matches!(i.next(), Some(Stmt::Illuminate { args, .. }) if args.len() == 3));
    assert!(matches!(i.next(), Some(Stmt::Solar { args, .. }) if args.is_empty()));
    assert!(matches!(i.next(), Some(Stmt::Solar { args, .. }) if args.len() == 2));
    assert!(matches!(i.next(), Some(Stmt::Gather(l)) if l.line == 13 && l.col == 1));
    assert_eq!(i.next(), Some(&Stmt::Empty));
    assert_eq!(i.next(), Some(&Stmt::Block(vec![])));
    assert!(matches!(i.next(), Some(Stmt::Expr(e)) if sx(e) == "(f x)"));
    assert_eq!(i.next(), None);
}

#[test]
fn located_errors() {
    let cases: [(&str, u32, u32, &str); 12] = [
        ("surface s() { a = b\n  x = 1; }", 2, 3, "expected ';' after expression, found 'x'"),
        ("surface s() { float = 1; }", 1, 21, "expected a variable name, found '='"),
        ("surface s( { }", 1, 12, "expected a parameter type, found '{'"),
        ("surface s() { if a) x; }", 1, 18, "expected '(' after 'if', found 'a'"),
        ("surface s() { x = ; }", 1, 19, "expected an expression, found ';'"),
        ("surface s() { x = 1;", 1, 21, "expected '}' to close the shader body, found end of input"),
        ("surface s() {\n\t1 = 2; }", 2, 2, "cannot assign to this expression (before '=')"),
        ("x = 1;", 1, 3, "expected '(' after the function name, found '='"),
        ("surface s() { break 0; }", 1, 21, "expected a level count of 1 or more after 'break'"),
        ("surface s() { float a[x]; }", 1, 23, "expected an array length, found 'x'"),
        ("surface s() { else; }", 1, 15, "'else' without 'if'"),
        ("surface s(float a = 1 float b) {}", 1, 23, "expected ';' or ')' after a parameter, found 'float'"),
    ];
    for (src, line, col, msg) in cases {
        let e = err(src);
        assert_eq!((e.file.as_str(), e.line, e.col, e.message.as_str()), ("t.sl", line, col, msg), "{src}");
    }
}

#[test]
fn errors_in_includes_and_macros_are_located_there() {
    let r = MemResolver {
        files: [("inc/lib.h".to_string(), "float f() {\n  return 1 1;\n}\n".to_string()), ("inc/bad.h".to_string(), "#define BAD(x) (x +)\n".to_string())].into_iter().collect(),
        dirs: vec!["inc".into()],
    };
    let e = parse("main.sl", "#include <lib.h>\nsurface s() {}\n", &r).err();
    assert_eq!(e.map(|e| e.to_string()).as_deref(), Some("inc/lib.h:2:12: error: expected ';' after 'return', found '1'"));
    // A syntax error inside a macro's expansion is reported at the macro's use.
    let e = parse("main.sl", "#include <bad.h>\nsurface s() {\n  x = 2 * BAD(3);\n}\n", &r).err();
    assert_eq!(e.map(|e| (e.file, e.line, e.col)), Some(("main.sl".to_string(), 3, 11)));
}

#[test]
fn deep_nesting_is_an_error_not_a_crash() {
    let run = |src: String| std::thread::Builder::new().stack_size(2 << 20).spawn(move || parse("t.sl", &src, &NoIncludes).map(|_| ())).map(|h| h.join().ok()).ok().flatten();
    // Just within the limit parses (on a 2 MiB stack, like a test thread).
    let fine = format!("surface s() {{ x = {}1{}; }}", "(".repeat(MAX_DEPTH - 10), ")".repeat(MAX_DEPTH - 10));
    assert_eq!(run(fine), Some(Ok(())));
    let fine = format!("surface s() {{ x = {}1; }}", "- ".repeat(MAX_DEPTH - 10));
    assert_eq!(run(fine), Some(Ok(())));
    let fine = format!("surface s() {{ x = 0{}; }}", " + a".repeat(MAX_DEPTH - 10));
    assert_eq!(run(fine), Some(Ok(())));
    for src in [
        format!("surface s() {{ x = {}1{}; }}", "(".repeat(100_000), ")".repeat(100_000)),
        format!("surface s() {{ {} }}", "{".repeat(100_000)),
        format!("surface s() {{ x = {}1; }}", "- ! ".repeat(50_000)),
        format!("surface s() {{ x = {}1; }}", "a ? b : ".repeat(50_000)),
        format!("surface s() {{ x = {}1; }}", "y = ".repeat(50_000)),
        format!("surface s() {{ x = {}1{}; }}", "f(".repeat(50_000), ")".repeat(50_000)),
        format!("surface s() {{ {} x; }}", "if (1) ".repeat(50_000)),
        format!("surface s() {{ x = 0{}; }}", " + a".repeat(50_000)),
        format!("surface s() {{ x = 0{}; }}", " . a * b".repeat(50_000)),
        format!("surface s() {{ x = a{}; }}", "[1]".repeat(50_000)),
        format!("surface s() {{ x = a{}; }}", "++".repeat(50_000)),
    ] {
        match run(src) {
            Some(Err(e)) => assert!(e.message.contains("nesting deeper"), "{e}"),
            other => panic!("{other:?}"),
        }
    }
}

/// Every `.sl` file of the shared shader folders parses.
#[test]
fn shared_shaders_parse() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/scenes");
    let dirs = [root.join("aqsis-shaders-standard"), root.join("aqsis-regression/shaders")];
    if !dirs.iter().all(|d| d.is_dir()) {
        assert!(std::env::var("REYES_REQUIRE_SHARED").as_deref() != Ok("1"), "shared shader folders missing under {}", root.display());
        eprintln!("skipping: shared shader folders not found under {}", root.display());
        return;
    }
    let mut count = 0;
    let mut failures = Vec::new();
    for dir in &dirs {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir).map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).collect()).unwrap_or_default();
        files.sort();
        for f in files.iter().filter(|f| f.extension().is_some_and(|x| x == "sl")) {
            count += 1;
            match parse_file(f, &[]) {
                Ok(u) if u.shaders.len() + u.functions.len() > 0 => {}
                Ok(_) => failures.push(format!("{}: no definitions", f.display())),
                Err(e) => failures.push(e.to_string()),
            }
        }
    }
    assert!(count > 60, "only {count} shaders found");
    assert!(failures.is_empty(), "{} of {count} failed:\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn parse_file_reads_includes_beside_and_in_dirs() {
    let dir = match tempfile::tempdir() {
        Ok(d) => d,
        Err(e) => panic!("{e}"),
    };
    let sub = dir.path().join("inc");
    let write = |p: PathBuf, s: &str| {
        if let Err(e) = std::fs::create_dir_all(p.parent().unwrap_or(dir.path())).and_then(|_| std::fs::write(&p, s)) {
            panic!("{e}");
        }
    };
    write(dir.path().join("a.h"), "#define A 1\n");
    write(sub.join("b.h"), "float b() { return A; }\n");
    write(dir.path().join("s.sl"), "#include \"a.h\"\n#include \"b.h\"\nsurface s() { Ci = b(); }\n");
    let u = match parse_file(&dir.path().join("s.sl"), std::slice::from_ref(&sub)) {
        Ok(u) => u,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(u.files.len(), 3);
    assert_eq!(u.functions[0].loc.file, 2);
    let e = parse_file(&dir.path().join("s.sl"), &[]).err();
    assert!(e.is_some_and(|e| e.line == 2 && e.col == 1 && e.message.contains("\"b.h\"")));
}

mod random {
    use super::*;
    use proptest::prelude::*;

    const SOUP: [&str; 48] = [
        "surface",
        "light",
        "float",
        "color",
        "point",
        "output",
        "uniform",
        "extern",
        "void",
        "if",
        "else",
        "for",
        "while",
        "return",
        "break",
        "continue",
        "illuminance",
        "solar",
        "gather",
        "x",
        "f",
        "\"s\"",
        "1",
        ".5",
        "(",
        ")",
        "{",
        "}",
        "[",
        "]",
        ";",
        ",",
        "=",
        "+=",
        "+",
        "-",
        "*",
        ".",
        "^",
        "?",
        ":",
        "++",
        "!",
        "&&",
        "<",
        "#define M(a) a M(",
        "#if 1\n",
        "\n#endif\n",
    ];

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let src = String::from_utf8_lossy(&bytes);
            let _ = parse("r.sl", &src, &NoIncludes);
        }

        /// Real shaders cut short and with a byte changed: realistic broken input.
        #[test]
        fn mutated_shaders_never_panic(which in 0usize..1000, cut in 0.0f64..1.0, at in 0.0f64..1.0, byte in any::<u8>()) {
            let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/scenes/aqsis-regression/shaders");
            let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
                .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "sl")).collect())
                .unwrap_or_default();
            files.sort();
            if let Some(f) = files.get(which % files.len().max(1)) {
                let mut bytes = std::fs::read(f).unwrap_or_default();
                bytes.truncate((bytes.len() as f64 * cut) as usize);
                let k = (bytes.len() as f64 * at) as usize;
                if k < bytes.len() {
                    bytes[k] = byte;
                }
                let r = crate::shading::preprocess::DirResolver { dirs: vec![dir.clone()] };
                let _ = parse(&f.display().to_string(), &String::from_utf8_lossy(&bytes), &r);
            }
        }

        #[test]
        fn token_soup_never_panics(picks in proptest::collection::vec(0..SOUP.len(), 0..80)) {
            let src: Vec<&str> = picks.iter().map(|&i| SOUP[i]).collect();
            let _ = parse("r.sl", &src.join(" "), &NoIncludes);
            let _ = parse("r.sl", &format!("surface s() {{ {} }}", src.join(" ")), &NoIncludes);
        }
    }
}

/// A large shader (many lines, many macro uses, one very long line) parses in linear time.
#[test]
fn large_input() {
    let mut src = String::from("#define SQ(x) ((x)*(x))\nsurface s() {\n");
    for i in 0..20_000 {
        src.push_str(&format!("  float v{i} = SQ(u + {i}) . (1, 2, 3);\n"));
    }
    src.push_str(&"x = a + b; ".repeat(50_000));
    src.push_str("\n}\n");
    let start = std::time::Instant::now();
    let u = ok(&src);
    assert_eq!(u.shaders[0].body.len(), 70_000);
    // Generous: about 0.1 s when optimised; quadratic behaviour would take minutes.
    assert!(start.elapsed().as_secs() < 20, "{:?}", start.elapsed());
}

/// The `sl_parse` fuzz target's set-up (core/fuzz/fuzz_targets/sl_parse.rs, kept in step by
/// hand): its include files work.
#[test]
fn fuzz_target_setup() {
    let mut resolver = MemResolver::default();
    resolver.files.insert("inc/m.h".to_string(), "#define SQ(x) ((x)*(x))\n#define PULSE(a,b,x) (step((a),(x)) - step((b),(x)))\n".to_string());
    resolver.files.insert("inc/f.h".to_string(), "#include \"m.h\"\nfloat f(float a) { return SQ(a); }\n".to_string());
    resolver.dirs.push("inc".to_string());
    let source = String::from_utf8_lossy(b"#include <f.h>\nsurface s() { Ci = f(PULSE(0, 1, s)); }\n");
    let u = parse("in.sl", &source, &resolver);
    assert_eq!(u.map(|u| (u.files, u.functions.len())).ok(), Some((vec!["in.sl".to_string(), "inc/f.h".to_string(), "inc/m.h".to_string()], 1)));
}

#[test]
fn message_passing_calls_named_like_shader_types_parse_as_calls() {
    let u = ok("light l() { float kd = 0; float a = surface(\"Kd\", kd); displacement(\"x\", kd); }");
    let text = format!("{:?}", u.shaders[0].body);
    assert!(text.contains("name: \"surface\"") && text.contains("name: \"displacement\""), "{text}");
}
