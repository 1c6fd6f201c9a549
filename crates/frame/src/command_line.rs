//! A stage's command line written back out from its options: each stage
//! crate's `to_args` builds its arguments with [`CommandLine`], beside its
//! clap options, so a supervisor starts a stage with exactly the settings
//! it holds (and a round-trip test per stage shows clap reads them back).
//!
//! What it is not: no parsing (clap does that) and no stage's options.

use std::ffi::{OsStr, OsString};

/// Arguments being written, in order.
#[derive(Debug, Default)]
pub struct CommandLine {
    args: Vec<OsString>,
}

impl CommandLine {
    pub fn new() -> CommandLine {
        CommandLine::default()
    }

    /// `NAME VALUE`, or `NAME=VALUE` when the value starts with `-` (a
    /// negative number, a path or instance name like `-x`), which clap
    /// would otherwise take for an option.
    pub fn option(&mut self, name: &str, value: impl AsRef<OsStr>) -> &mut CommandLine {
        let value = value.as_ref();
        if value.as_encoded_bytes().first() == Some(&b'-') {
            let mut joined = OsString::from(format!("{name}="));
            joined.push(value);
            self.args.push(joined);
        } else {
            self.args.push(name.into());
            self.args.push(value.into());
        }
        self
    }

    /// [`option`](Self::option) when there is a value, nothing otherwise.
    pub fn optional(&mut self, name: &str, value: Option<impl AsRef<OsStr>>) -> &mut CommandLine {
        if let Some(value) = value {
            self.option(name, value);
        }
        self
    }

    /// `NAME` when `set`.
    pub fn flag(&mut self, name: &str, set: bool) -> &mut CommandLine {
        if set {
            self.args.push(name.into());
        }
        self
    }

    pub fn into_args(self) -> Vec<OsString> {
        self.args
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_follow_their_option_joined_when_they_look_like_an_option() {
        let mut line = CommandLine::new();
        line.option("--camera", "3")
            .option("--floor-mm", "-5")
            .option("--instance", "-x")
            .optional("--fps", Some("0"))
            .optional("--frames", None::<&str>)
            .flag("--reconnect", true)
            .flag("--loop", false);
        assert_eq!(
            line.into_args(),
            [
                "--camera",
                "3",
                "--floor-mm=-5",
                "--instance=-x",
                "--fps",
                "0",
                "--reconnect"
            ]
        );
    }
}
