"""Data in and out: campaign stores, HYPER DRIVE datasets, ROS bags, ENVI and npz."""

from hyperdrive.io.campaign import Campaign, CampaignWriter, expected_white_counts, open_campaign

__all__ = ["Campaign", "CampaignWriter", "expected_white_counts", "open_campaign"]
