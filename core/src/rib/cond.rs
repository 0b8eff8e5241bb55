//! Conditional RIB (`IfBegin`/`ElseIf` expressions, RISpec 3.3 / PRMan).
//!
//! Grammar, loosest binding first:
//!
//! ```text
//! or      := and ( "||" and )*
//! and     := compare ( "&&" compare )*
//! compare := unary [ ( "==" | "!=" | "<" | ">" | "<=" | ">=" | "=~" ) unary ]
//! unary   := "!" unary | "-" unary | primary
//! primary := number | 'string' | "string" | $variable | "(" or ")"
//! ```
//!
//! Values are numbers (f64) or strings. Comparisons of two numbers are numeric; of two strings,
//! byte-wise; a string and a number compare numerically when the string reads as a number, else
//! as strings. `=~` matches the left side against the right as a glob (`*`, `?`, `[a-z]`,
//! `[!x]`, `\` escapes). A number is true when non-zero, a string when non-empty; `!`, `&&`,
//! `||` and comparisons give 1 or 0. Variables are `$name` with `name` made of letters, digits,
//! `_`, `:` and `.`, resolved by the caller (the parser: `$Frame`, `$category:name` options).

use std::fmt;

/// A value of a condition expression.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// A number.
    Num(f64),
    /// A string.
    Str(String),
}

impl Value {
    fn truthy(&self) -> bool {
        match self {
            Value::Num(n) => *n != 0.0,
            Value::Str(s) => !s.is_empty(),
        }
    }

    fn text(&self) -> String {
        match self {
            Value::Str(s) => s.clone(),
            Value::Num(n) if n.fract() == 0.0 && n.abs() < 1e15 => format!("{}", *n as i64),
            Value::Num(n) => format!("{n}"),
        }
    }

    fn number(&self) -> Option<f64> {
        match self {
            Value::Num(n) => Some(*n),
            Value::Str(s) => s.trim().parse().ok(),
        }
    }
}

fn bool_value(b: bool) -> Value {
    Value::Num(if b { 1.0 } else { 0.0 })
}

/// A malformed or ill-typed expression: what and where (0-based byte offset in the expression).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{message} at offset {offset} of the condition")]
pub struct CondError {
    /// Byte offset in the expression.
    pub offset: usize,
    /// What is wrong.
    pub message: String,
}

/// A binary operator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    /// `||`
    Or,
    /// `&&`
    And,
    /// `==`
    Eq,
    /// `!=`
    Ne,
    /// `<`
    Lt,
    /// `>`
    Gt,
    /// `<=`
    Le,
    /// `>=`
    Ge,
    /// `=~` (glob match)
    Glob,
}

impl fmt::Display for BinOp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BinOp::Or => "||",
            BinOp::And => "&&",
            BinOp::Eq => "==",
            BinOp::Ne => "!=",
            BinOp::Lt => "<",
            BinOp::Gt => ">",
            BinOp::Le => "<=",
            BinOp::Ge => ">=",
            BinOp::Glob => "=~",
        })
    }
}

/// A parsed condition.
#[derive(Clone, Debug, PartialEq)]
pub enum Expr {
    /// A literal.
    Lit(Value),
    /// `$name`, with its offset for messages.
    Var(String, usize),
    /// `!e`.
    Not(Box<Expr>),
    /// `-e`, with its offset.
    Neg(Box<Expr>, usize),
    /// `a op b`, with the operator's offset.
    Bin(BinOp, Box<Expr>, Box<Expr>, usize),
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Num(f64),
    Str(String),
    Var(String),
    Op(BinOp),
    Not,
    Minus,
    Open,
    Close,
    End,
}

struct Lexer<'a> {
    src: &'a [u8],
    pos: usize,
}

impl Lexer<'_> {
    fn err<T>(&self, offset: usize, message: impl Into<String>) -> Result<T, CondError> {
        Err(CondError { offset, message: message.into() })
    }

    /// The next token and its offset.
    fn next(&mut self) -> Result<(Tok, usize), CondError> {
        while self.pos < self.src.len() && self.src[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        let start = self.pos;
        let Some(&c) = self.src.get(self.pos) else { return Ok((Tok::End, start)) };
        let two = self.src.get(self.pos..self.pos + 2);
        let op2 = match two {
            Some(b"||") => Some(BinOp::Or),
            Some(b"&&") => Some(BinOp::And),
            Some(b"==") => Some(BinOp::Eq),
            Some(b"!=") => Some(BinOp::Ne),
            Some(b"<=") => Some(BinOp::Le),
            Some(b">=") => Some(BinOp::Ge),
            Some(b"=~") => Some(BinOp::Glob),
            _ => None,
        };
        if let Some(op) = op2 {
            self.pos += 2;
            return Ok((Tok::Op(op), start));
        }
        self.pos += 1;
        let tok = match c {
            b'<' => Tok::Op(BinOp::Lt),
            b'>' => Tok::Op(BinOp::Gt),
            b'!' => Tok::Not,
            b'-' => Tok::Minus,
            b'(' => Tok::Open,
            b')' => Tok::Close,
            b'\'' | b'"' => {
                let mut text = Vec::new();
                loop {
                    match self.src.get(self.pos) {
                        None => return self.err(start, "unterminated string"),
                        Some(&q) if q == c => {
                            self.pos += 1;
                            break;
                        }
                        Some(b'\\') if self.pos + 1 < self.src.len() => {
                            text.push(self.src[self.pos + 1]);
                            self.pos += 2;
                        }
                        Some(&b) => {
                            text.push(b);
                            self.pos += 1;
                        }
                    }
                }
                Tok::Str(String::from_utf8_lossy(&text).into_owned())
            }
            b'$' => {
                let begin = self.pos;
                while self.src.get(self.pos).is_some_and(|&b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b':' | b'.')) {
                    self.pos += 1;
                }
                if self.pos == begin {
                    return self.err(start, "'$' without a variable name");
                }
                Tok::Var(String::from_utf8_lossy(&self.src[begin..self.pos]).into_owned())
            }
            b'0'..=b'9' | b'.' => {
                while self.src.get(self.pos).is_some_and(|&b| b.is_ascii_digit() || b == b'.') {
                    self.pos += 1;
                }
                if self.src.get(self.pos).is_some_and(|&b| b == b'e' || b == b'E') {
                    let save = self.pos;
                    self.pos += 1;
                    if self.src.get(self.pos).is_some_and(|&b| b == b'+' || b == b'-') {
                        self.pos += 1;
                    }
                    if self.src.get(self.pos).is_some_and(u8::is_ascii_digit) {
                        while self.src.get(self.pos).is_some_and(u8::is_ascii_digit) {
                            self.pos += 1;
                        }
                    } else {
                        self.pos = save;
                    }
                }
                let text = String::from_utf8_lossy(&self.src[start..self.pos]);
                match text.parse::<f64>() {
                    Ok(n) => Tok::Num(n),
                    Err(_) => return self.err(start, format!("bad number \"{text}\"")),
                }
            }
            b if b.is_ascii_alphabetic() || b == b'_' => {
                while self.src.get(self.pos).is_some_and(|&b| b.is_ascii_alphanumeric() || b == b'_') {
                    self.pos += 1;
                }
                let word = String::from_utf8_lossy(&self.src[start..self.pos]);
                return self.err(start, format!("unquoted word \"{word}\" (strings need quotes, variables a '$')"));
            }
            b'=' => return self.err(start, "'=' is not an operator (use '==' or '=~')"),
            _ => return self.err(start, format!("unexpected character '{}'", char::from(c))),
        };
        Ok((tok, start))
    }
}

struct Parser<'a> {
    lx: Lexer<'a>,
    tok: Tok,
    at: usize,
}

impl Parser<'_> {
    fn bump(&mut self) -> Result<(), CondError> {
        (self.tok, self.at) = self.lx.next()?;
        Ok(())
    }

    fn or(&mut self) -> Result<Expr, CondError> {
        let mut left = self.and()?;
        while self.tok == Tok::Op(BinOp::Or) {
            let at = self.at;
            self.bump()?;
            left = Expr::Bin(BinOp::Or, Box::new(left), Box::new(self.and()?), at);
        }
        Ok(left)
    }

    fn and(&mut self) -> Result<Expr, CondError> {
        let mut left = self.compare()?;
        while self.tok == Tok::Op(BinOp::And) {
            let at = self.at;
            self.bump()?;
            left = Expr::Bin(BinOp::And, Box::new(left), Box::new(self.compare()?), at);
        }
        Ok(left)
    }

    fn compare(&mut self) -> Result<Expr, CondError> {
        let left = self.unary()?;
        let Tok::Op(op) = self.tok else { return Ok(left) };
        if matches!(op, BinOp::Or | BinOp::And) {
            return Ok(left);
        }
        let at = self.at;
        self.bump()?;
        let right = self.unary()?;
        if let Tok::Op(next) = self.tok
            && !matches!(next, BinOp::Or | BinOp::And)
        {
            return Err(CondError { offset: self.at, message: format!("'{next}' after a comparison: add parentheses") });
        }
        Ok(Expr::Bin(op, Box::new(left), Box::new(right), at))
    }

    fn unary(&mut self) -> Result<Expr, CondError> {
        match self.tok {
            Tok::Not => {
                self.bump()?;
                Ok(Expr::Not(Box::new(self.unary()?)))
            }
            Tok::Minus => {
                let at = self.at;
                self.bump()?;
                Ok(Expr::Neg(Box::new(self.unary()?), at))
            }
            _ => self.primary(),
        }
    }

    fn primary(&mut self) -> Result<Expr, CondError> {
        let at = self.at;
        let e = match std::mem::replace(&mut self.tok, Tok::End) {
            Tok::Num(n) => Expr::Lit(Value::Num(n)),
            Tok::Str(s) => Expr::Lit(Value::Str(s)),
            Tok::Var(v) => Expr::Var(v, at),
            Tok::Open => {
                self.bump()?;
                let inner = self.or()?;
                if self.tok != Tok::Close {
                    return Err(CondError { offset: self.at, message: "expected ')'".into() });
                }
                inner
            }
            Tok::End => return Err(CondError { offset: at, message: "expected a value, found the end".into() }),
            Tok::Close => return Err(CondError { offset: at, message: "expected a value, found ')'".into() }),
            Tok::Op(op) => return Err(CondError { offset: at, message: format!("expected a value, found '{op}'") }),
            Tok::Not | Tok::Minus => return Err(CondError { offset: at, message: "expected a value".into() }),
        };
        self.bump()?;
        Ok(e)
    }
}

/// Parses a condition expression.
pub fn parse(expr: &str) -> Result<Expr, CondError> {
    let mut p = Parser { lx: Lexer { src: expr.as_bytes(), pos: 0 }, tok: Tok::End, at: 0 };
    p.bump()?;
    let e = p.or()?;
    if p.tok != Tok::End {
        return Err(CondError { offset: p.at, message: "unexpected text after the expression".into() });
    }
    Ok(e)
}

/// Evaluates `e`; `lookup` resolves a variable name (without the `$`), `None` when undefined,
/// which evaluates as the empty string (callers may warn about it).
pub fn eval(e: &Expr, lookup: &mut dyn FnMut(&str, usize) -> Option<Value>) -> Result<Value, CondError> {
    Ok(match e {
        Expr::Lit(v) => v.clone(),
        Expr::Var(name, at) => lookup(name, *at).unwrap_or(Value::Str(String::new())),
        Expr::Not(inner) => bool_value(!eval(inner, lookup)?.truthy()),
        Expr::Neg(inner, at) => match eval(inner, lookup)?.number() {
            Some(n) => Value::Num(-n),
            None => return Err(CondError { offset: *at, message: "'-' of a string that is not a number".into() }),
        },
        Expr::Bin(BinOp::Or, a, b, _) => bool_value(eval(a, lookup)?.truthy() || eval(b, lookup)?.truthy()),
        Expr::Bin(BinOp::And, a, b, _) => bool_value(eval(a, lookup)?.truthy() && eval(b, lookup)?.truthy()),
        Expr::Bin(BinOp::Glob, a, b, _) => {
            let (text, pattern) = (eval(a, lookup)?.text(), eval(b, lookup)?.text());
            bool_value(glob_match(pattern.as_bytes(), text.as_bytes()))
        }
        Expr::Bin(op, a, b, _) => {
            let (a, b) = (eval(a, lookup)?, eval(b, lookup)?);
            let ordering = match (&a, &b) {
                (Value::Str(x), Value::Str(y)) => x.as_bytes().cmp(y.as_bytes()),
                _ => match (a.number(), b.number()) {
                    // NaN compares unequal to everything.
                    (Some(x), Some(y)) => match x.partial_cmp(&y) {
                        Some(o) => o,
                        None => return Ok(bool_value(*op == BinOp::Ne)),
                    },
                    _ => a.text().as_bytes().cmp(b.text().as_bytes()),
                },
            };
            use std::cmp::Ordering::*;
            bool_value(match op {
                BinOp::Eq => ordering == Equal,
                BinOp::Ne => ordering != Equal,
                BinOp::Lt => ordering == Less,
                BinOp::Gt => ordering == Greater,
                BinOp::Le => ordering != Greater,
                BinOp::Ge => ordering != Less,
                BinOp::Or | BinOp::And | BinOp::Glob => false,
            })
        }
    })
}

/// Parses and evaluates a condition to true or false.
pub fn evaluate(expr: &str, lookup: &mut dyn FnMut(&str, usize) -> Option<Value>) -> Result<bool, CondError> {
    Ok(eval(&parse(expr)?, lookup)?.truthy())
}

/// Glob match of the whole `text`: `*` any run, `?` one byte, `[...]` a set (ranges `a-z`,
/// negation `[!...]` or `[^...]`), `\` takes the next byte literally.
pub fn glob_match(pattern: &[u8], text: &[u8]) -> bool {
    // Iterative with one backtrack point for the last `*` (linear in practice, no recursion).
    let (mut p, mut t) = (0, 0);
    let mut star: Option<(usize, usize)> = None;
    while t < text.len() {
        if p < pattern.len() {
            match pattern[p] {
                b'*' => {
                    star = Some((p, t));
                    p += 1;
                    continue;
                }
                b'?' => {
                    p += 1;
                    t += 1;
                    continue;
                }
                b'[' => match match_set(pattern, p, text[t]) {
                    Some((true, next)) => {
                        p = next;
                        t += 1;
                        continue;
                    }
                    Some((false, _)) => {}
                    // Not a closed set: an ordinary '['.
                    None if text[t] == b'[' => {
                        p += 1;
                        t += 1;
                        continue;
                    }
                    None => {}
                },
                b'\\' if p + 1 < pattern.len() && pattern[p + 1] == text[t] => {
                    p += 2;
                    t += 1;
                    continue;
                }
                // An escaped byte that differs: no match here (not a literal backslash).
                b'\\' if p + 1 < pattern.len() => {}
                c if c == text[t] => {
                    p += 1;
                    t += 1;
                    continue;
                }
                _ => {}
            }
        }
        match star {
            Some((sp, st)) => {
                p = sp + 1;
                t = st + 1;
                star = Some((sp, st + 1));
            }
            None => return false,
        }
    }
    pattern[p..].iter().all(|&c| c == b'*')
}

/// A `[...]` set starting at `pattern[p]`: whether `c` is in it, and the index after it; `None`
/// when the set is not closed (then `[` is an ordinary character).
fn match_set(pattern: &[u8], p: usize, c: u8) -> Option<(bool, usize)> {
    let mut i = p + 1;
    let negate = matches!(pattern.get(i), Some(b'!' | b'^'));
    if negate {
        i += 1;
    }
    let mut found = false;
    let mut first = true;
    loop {
        let &lo = pattern.get(i)?;
        if lo == b']' && !first {
            return Some((found != negate, i + 1));
        }
        first = false;
        if pattern.get(i + 1) == Some(&b'-') && pattern.get(i + 2).is_some_and(|&b| b != b']') {
            let hi = pattern[i + 2];
            found |= lo <= c && c <= hi;
            i += 3;
        } else {
            found |= lo == c;
            i += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars(name: &str, _at: usize) -> Option<Value> {
        match name {
            "Frame" => Some(Value::Num(12.0)),
            "user:pass" => Some(Value::Str("shadow".into())),
            "user:count" => Some(Value::Str("3".into())),
            _ => None,
        }
    }

    fn eval_str(e: &str) -> bool {
        evaluate(e, &mut vars).unwrap_or_else(|err| panic!("{e}: {err}"))
    }

    fn error(e: &str) -> CondError {
        match evaluate(e, &mut vars) {
            Err(err) => err,
            Ok(v) => panic!("{e}: expected an error, got {v}"),
        }
    }

    #[test]
    fn comparisons_of_numbers() {
        assert!(eval_str("$Frame == 12") && !eval_str("$Frame == 13"));
        assert!(eval_str("$Frame != 13") && !eval_str("$Frame != 12"));
        assert!(eval_str("$Frame < 13") && !eval_str("$Frame < 12"));
        assert!(eval_str("$Frame > 11") && !eval_str("$Frame > 12"));
        assert!(eval_str("$Frame <= 12") && !eval_str("$Frame <= 11"));
        assert!(eval_str("$Frame >= 12") && !eval_str("$Frame >= 13"));
        assert!(eval_str("1.5e1 > 12") && eval_str("-1 < 0") && eval_str(".5 == 0.5"));
    }

    #[test]
    fn comparisons_of_strings_and_mixed() {
        assert!(eval_str("$user:pass == 'shadow'") && !eval_str("$user:pass == \"beauty\""));
        assert!(eval_str("'abc' < 'abd'") && eval_str("'b' > 'abc'"));
        assert!(eval_str("$user:count == 3"), "a numeric string compares as a number");
        assert!(eval_str("$user:count < 10"), "numerically, not as text ('3' > '10')");
        assert!(eval_str("'x' != 1"));
    }

    #[test]
    fn glob_matching() {
        assert!(eval_str("$user:pass =~ 'sha*'") && eval_str("$user:pass =~ '*dow'") && eval_str("$user:pass =~ 's?adow'"));
        assert!(eval_str("$user:pass =~ '[rs]hadow'") && !eval_str("$user:pass =~ '[!s]hadow'"));
        assert!(!eval_str("$user:pass =~ 'sha'"), "the whole string must match");
        assert!(eval_str("$Frame =~ '1[0-9]'"));
        assert!(glob_match(b"a\\*b", b"a*b") && !glob_match(b"a\\*b", b"axb"));
        assert!(!glob_match(b"\\a", b"\\"), "an escape is not a literal backslash");
        assert!(glob_match(b"*a*b*c*", b"xxaxxbxxc") && !glob_match(b"*a*b*c*", b"xxaxxcxxb"));
        assert!(glob_match(b"[a", b"[a"), "an unclosed set is literal");
    }

    #[test]
    fn boolean_operators_and_precedence() {
        assert!(eval_str("$Frame == 12 && $user:pass == 'shadow'"));
        assert!(!eval_str("$Frame == 12 && $user:pass == 'beauty'"));
        assert!(eval_str("$Frame == 1 || $user:pass == 'shadow'"));
        assert!(!eval_str("$Frame == 1 || $user:pass == 'beauty'"));
        assert!(eval_str("!($Frame == 1)") && !eval_str("!1") && eval_str("!0") && eval_str("!''"));
        // && binds tighter than ||.
        assert!(eval_str("1 || 0 && 0"));
        assert!(!eval_str("(1 || 0) && 0"));
        assert!(eval_str("((($Frame)))"));
    }

    #[test]
    fn an_undefined_variable_is_the_empty_string() {
        assert!(!eval_str("$user:missing") && eval_str("$user:missing == ''") && eval_str("!$nothing"));
    }

    #[test]
    fn malformed_expressions_name_the_offset() {
        assert_eq!(error("$Frame = 1"), CondError { offset: 7, message: "'=' is not an operator (use '==' or '=~')".into() });
        assert_eq!(error("($Frame == 1"), CondError { offset: 12, message: "expected ')'".into() });
        assert_eq!(error("$Frame == "), CondError { offset: 10, message: "expected a value, found the end".into() });
        assert_eq!(error("'abc"), CondError { offset: 0, message: "unterminated string".into() });
        assert_eq!(error("$user:pass == shadow").offset, 14);
        assert_eq!(error("1 == 1 == 1").offset, 7);
        assert_eq!(error("1 1").offset, 2);
        assert_eq!(error("$ == 1").offset, 0);
        assert_eq!(error("").offset, 0);
        assert_eq!(error("-'abc'").offset, 0);
        assert_eq!(error("1 # 2").offset, 2);
    }
}
