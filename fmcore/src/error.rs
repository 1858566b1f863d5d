//! One error type for the whole workspace. Every message is a single line that names the file
//! (or argument) and the problem; the tools print it as `fm-xxx: MESSAGE` and exit with
//! [`FmError::exit_code`].

use std::fmt;

/// What went wrong, which decides the exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// Bad command line (exit 2).
    Usage,
    /// A file that cannot be read, or whose content is malformed or inconsistent (exit 1).
    Input,
    /// An output that cannot be written (exit 1).
    Output,
    /// A numerical failure: factorisation, non-convergence (exit 1).
    Numeric,
}

#[derive(Debug, Clone)]
pub struct FmError {
    pub kind: ErrorKind,
    pub msg: String,
}

pub type Result<T> = std::result::Result<T, FmError>;

impl FmError {
    pub fn usage(msg: impl Into<String>) -> Self {
        FmError { kind: ErrorKind::Usage, msg: msg.into() }
    }
    pub fn input(msg: impl Into<String>) -> Self {
        FmError { kind: ErrorKind::Input, msg: msg.into() }
    }
    pub fn output(msg: impl Into<String>) -> Self {
        FmError { kind: ErrorKind::Output, msg: msg.into() }
    }
    pub fn numeric(msg: impl Into<String>) -> Self {
        FmError { kind: ErrorKind::Numeric, msg: msg.into() }
    }
    /// Prefix the message with a file name or argument: `a.off: face 3 ...`.
    pub fn context(mut self, what: impl fmt::Display) -> Self {
        self.msg = format!("{what}: {}", self.msg);
        self
    }
    pub fn exit_code(&self) -> i32 {
        match self.kind {
            ErrorKind::Usage => 2,
            _ => 1,
        }
    }
}

impl fmt::Display for FmError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Always one line.
        write!(f, "{}", self.msg.replace('\n', " "))
    }
}

impl std::error::Error for FmError {}

impl From<std::io::Error> for FmError {
    fn from(e: std::io::Error) -> Self {
        FmError::input(e.to_string())
    }
}

/// `result.ctx("a.off")?` adds the file name to any error.
pub trait Context<T> {
    fn ctx(self, what: impl fmt::Display) -> Result<T>;
}

impl<T, E: Into<FmError>> Context<T> for std::result::Result<T, E> {
    fn ctx(self, what: impl fmt::Display) -> Result<T> {
        self.map_err(|e| e.into().context(what))
    }
}

/// Fail with an input error unless every value is finite.
pub fn check_finite(values: &[f64], what: &str) -> Result<()> {
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(FmError::input(format!("{what} contains a non-finite value ({}) at flat index {i}", values[i])));
    }
    Ok(())
}
