//! One line for an error and its causes, as the binaries print it: each cause once. Many
//! errors here include their source in their own message (so a table's error column or a log
//! line is whole on its own) and also return it as their `source()`; printing the chain as
//! `{e:#}` would then say every cause twice.

use std::error::Error;

/// `error: cause: cause`, leaving out a cause whose text the message so far already holds.
pub fn error_chain(e: &(dyn Error + 'static)) -> String {
    let mut line = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        cause = c.source();
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Leaf;
    impl std::fmt::Display for Leaf {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("disk full")
        }
    }
    impl Error for Leaf {}

    #[derive(Debug)]
    struct Outer(bool, Leaf);
    impl std::fmt::Display for Outer {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            if self.0 {
                write!(f, "cannot write t.mcap: {}", self.1)
            } else {
                f.write_str("cannot write t.mcap")
            }
        }
    }
    impl Error for Outer {
        fn source(&self) -> Option<&(dyn Error + 'static)> {
            Some(&self.1)
        }
    }

    #[test]
    fn each_cause_is_said_once() {
        assert_eq!(
            error_chain(&Outer(true, Leaf)),
            "cannot write t.mcap: disk full"
        );
        assert_eq!(
            error_chain(&Outer(false, Leaf)),
            "cannot write t.mcap: disk full"
        );
    }
}
