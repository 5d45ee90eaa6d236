"""acbb_ros: quasi-static angular-contact-ball-bearing model with a localized outer-raceway defect."""
