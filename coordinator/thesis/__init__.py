"""The thesis reproduced: every chapter's numbers beside ours (``gridswarm reproduce``)."""
