//! `coordinator` — placeholder; filled by its issue.
