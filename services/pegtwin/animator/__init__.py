"""The animator: plan segments in, skeleton poses out (its checker is ``pegtwin.checks.poses``)."""
