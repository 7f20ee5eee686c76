//! TODO(owner): see /work/plan.md
