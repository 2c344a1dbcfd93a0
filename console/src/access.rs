//! Who may do what: the console listens on the loopback interface unless told otherwise; on
//! any other address it needs a token, and every request that changes something (a setting,
//! the release of a stop) must carry it. The token is never logged or echoed.

use std::net::SocketAddr;

/// The access rule of one console.
#[derive(Clone)]
pub struct Access {
    token: Option<String>,
}

impl std::fmt::Debug for Access {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the token itself.
        f.debug_struct("Access")
            .field("token", &self.token.as_ref().map(|_| "<set>"))
            .finish()
    }
}

/// Why the console refuses to start on an address.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum AccessError {
    /// Another address than loopback without `--remote`.
    #[error(
        "--bind {0}: not a loopback address; a console another computer can reach needs --remote and a token (--token-file)"
    )]
    NotLoopback(SocketAddr),
    /// `--remote` without a token.
    #[error("--remote needs a token: --token-file FILE (one line, at least 16 characters)")]
    NoToken,
    /// A token too short to be one.
    #[error("the token in --token-file is {0} characters; at least 16 are needed")]
    WeakToken(usize),
}

/// The shortest token taken.
pub const MIN_TOKEN: usize = 16;

impl Access {
    /// The rule for listening on `addr`: loopback needs nothing (a token given is still
    /// required for changes); any other address needs `remote` and a token.
    pub fn new(addr: SocketAddr, remote: bool, token: Option<String>) -> Result<Self, AccessError> {
        let token = token.map(|t| t.trim().to_string());
        if let Some(t) = &token
            && t.chars().count() < MIN_TOKEN
        {
            return Err(AccessError::WeakToken(t.chars().count()));
        }
        if !addr.ip().is_loopback() {
            if !remote {
                return Err(AccessError::NotLoopback(addr));
            }
            if token.is_none() {
                return Err(AccessError::NoToken);
            }
        }
        Ok(Self { token })
    }

    /// Whether changes need a token.
    pub fn token_required(&self) -> bool {
        self.token.is_some()
    }

    /// Whether a request carrying `given` may change settings (constant time in the token's
    /// bytes: no timing tells how much of a guess was right).
    pub fn may_change(&self, given: Option<&str>) -> bool {
        let Some(want) = &self.token else {
            return true;
        };
        let Some(given) = given else {
            return false;
        };
        let (a, b) = (want.as_bytes(), given.as_bytes());
        let mut diff = a.len() ^ b.len();
        for (i, x) in a.iter().enumerate() {
            diff |= usize::from(x ^ b.get(i).copied().unwrap_or(0));
        }
        diff == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_by_default_another_address_only_with_a_token() {
        let local: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let any: SocketAddr = "0.0.0.0:8080".parse().unwrap();
        let a = Access::new(local, false, None).unwrap();
        assert!(!a.token_required() && a.may_change(None));
        assert_eq!(
            Access::new(any, false, None).unwrap_err(),
            AccessError::NotLoopback(any)
        );
        assert_eq!(
            Access::new(any, true, None).unwrap_err(),
            AccessError::NoToken
        );
        assert_eq!(
            Access::new(any, true, Some("short".into())).unwrap_err(),
            AccessError::WeakToken(5)
        );
        let t = "0123456789abcdef-token";
        let a = Access::new(any, true, Some(format!("{t}\n"))).unwrap();
        assert!(a.token_required());
        assert!(a.may_change(Some(t)));
        for wrong in [
            "",
            "0123456789abcdef",
            "0123456789abcdef-tokem",
            "0123456789abcdef-token!",
        ] {
            assert!(!a.may_change(Some(wrong)), "{wrong}");
        }
        assert!(!a.may_change(None));
        // The token never shows in a debug print.
        assert!(!format!("{a:?}").contains(t));
        let v6: SocketAddr = "[::1]:80".parse().unwrap();
        assert!(Access::new(v6, false, None).is_ok());
    }
}
