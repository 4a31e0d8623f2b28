profile: none
